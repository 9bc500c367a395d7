"""labelbot wire: the bottom layer. Message types and their CDR/JSON encodings, zenoh keys, the bus,
and the spatial maths (transforms, quaternions) that every other package shares.

Imports no other labelbot package (tests/test_layers.py)."""

import os as _os

# OpenCV's own image size limit, read once when cv2 is imported: a backstop behind the header check
# of labelbot.wire.images (its MAX_IMAGE_PIXELS); a limit the environment sets is kept
_os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", "50000000")
