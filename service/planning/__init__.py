"""labelbot.service.planning: where the robot goes to see an object, pure numpy/scipy (no I/O, no clock).

Grids and boxes in, stops out: the floor grid (``grid.py``: free / occupied / unknown cells, inflation by the
robot's radius, the distance the robot drives to each free cell), the object's faces and what a camera pose
sees of them (``faces.py``: samples, field of view, incidence, occlusion by other boxes and by the grid), the
coverage a set of views reaches (``coverage.py``) and the next-best-view plan (``nbv.py``). docs/scan-plan.md.
"""
