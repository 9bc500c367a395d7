"""The dataset: labeled objects and per-view labels (labeling.py), the crash-safe session writer and
reader (session.py, atomic.py, ply.py), previews, and the training-format exports (export/)."""
