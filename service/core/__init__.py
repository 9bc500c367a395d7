"""The labeling core: the service's worker, dialog pump, placement, scan, writer thread. Imports no adapter."""
