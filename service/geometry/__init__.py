"""The paper's geometry: lens model (lens.py), fingertip 3D (fingertip.py), the robust point of a
pointing (sampler.py), the cuboid fit with eq. (1)-(7) and the one corner order (cuboid.py), the box
re-placement with eq. (8)-(9) (transforms.py), projection, clouds, per-view refinement, instance
masks (masks.py) and the evaluation metrics. Pure numpy/scipy (and OpenCV's image operations in
masks.py): no I/O, no threads."""
