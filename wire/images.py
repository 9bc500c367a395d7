"""Images from outside (the bus, a bag, a folder, a session on disk), decoded through one guard.

Every JPEG or PNG labelbot did not just encode itself is decoded by :func:`decode_image` (or
:func:`read_image` for a file): the frame size comes from the header the decoder itself will use,
read without decoding a pixel, and an image declaring more than ``max_pixels`` is refused before
the decoder allocates anything (a 50 kB JPEG may declare 30000 x 30000 pixels: 2.7 GB).

The JPEG header is read by the rules of libjpeg's marker reader (``jdmarker.c``, the reader behind
OpenCV's decoder), so the size is the one libjpeg will decode:

* the data starts with exactly ``FF D8`` (SOI);
* before every marker, bytes other than ``FF`` are skipped (libjpeg warns "extraneous data"), any
  number of ``FF`` fill bytes are skipped, and ``FF 00`` (a stuffed zero) is no marker;
* a marker segment (APPn, COM, DQT, DHT, DAC, DRI, DNL) is skipped by its length as data, so a frame
  header inside a comment is never read as one; RSTn and TEM carry no length;
* the first SOF gives the size: SOF0/1 (Huffman sequential), SOF2 (progressive), SOF3 (lossless),
  SOF9/10/11 (arithmetic); a second SOF, a second SOI, another SOFn type, EOI or an unknown marker
  before the first SOS, a zero size, a frame header whose length does not match its components, or
  data that ends before the SOS are refused (libjpeg fails on each of them too), and so is a frame
  of more than 4 components (libjpeg allows 10; no camera makes them).

PNG: libpng reads the IHDR chunk first (it must be the first chunk), so its width and height are
the size. PGM/PPM (a replayed depth folder): the header's width and height (``#`` comments skipped,
as OpenCV's reader does). TIFF (a replayed depth folder): the first directory's ImageWidth and
ImageLength, the one OpenCV reads (BigTIFF, a tag given twice or as a list is refused). Other
formats are refused here.

Defence in depth: OpenCV has its own limit, read once when ``cv2`` is imported
(``OPENCV_IO_MAX_IMAGE_PIXELS``); importing this package sets it to :data:`MAX_IMAGE_PIXELS` unless
the environment sets it (see ``labelbot/wire/__init__.py``).
"""
from __future__ import annotations

import os
import pathlib
import struct

import cv2
import numpy as np

__all__ = ["ImageError", "MAX_IMAGE_PIXELS", "MAX_IMAGE_BYTES", "MAX_FRAME_PIXELS", "decode_image", "image_size",
           "jpeg_size", "png_size", "pnm_size", "read_image", "tiff_size", "try_read_image"]

# the largest image any labelbot path reads (MediaPipe's limit of drivers/hands.py as well)
MAX_IMAGE_PIXELS = 50_000_000
# the largest camera frame: the Azure Kinect's largest color mode, 4096 x 3072
MAX_FRAME_PIXELS = 4096 * 3072
MAX_IMAGE_BYTES = 256 * 1024 * 1024      # an image file larger than this is not read

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_SOF_MARKERS = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC9, 0xCA, 0xCB})
_UNSUPPORTED_SOF = frozenset({0xC5, 0xC6, 0xC7, 0xC8, 0xCD, 0xCE, 0xCF})
_SEGMENTS = frozenset({0xC4, 0xCC, 0xDB, 0xDC, 0xDD, 0xFE, *range(0xE0, 0xF0)})   # DHT DAC DQT DNL DRI COM APPn
_STANDALONE = frozenset({0x01, *range(0xD0, 0xD8)})                              # TEM, RST0..7
_TABLES = frozenset({0xC4, 0xCC, 0xDB, 0xDD})      # their reader fails on a length below 2 (APPn, COM skip it)
_SOI, _EOI, _SOS = 0xD8, 0xD9, 0xDA


class ImageError(ValueError):
    """The bytes are not an image this guard lets the decoder read; the message says why."""


def _next_marker(data: bytes, i: int) -> tuple[int, int]:
    """libjpeg's ``next_marker``: (marker, index after it) from ``i``; skips junk, fill bytes and FF 00."""
    n = len(data)
    while True:
        while i < n and data[i] != 0xFF:        # extraneous bytes
            i += 1
        while i < n and data[i] == 0xFF:        # fill bytes
            i += 1
        if i >= n:
            raise ImageError("the JPEG ends before its frame header")
        if data[i] != 0x00:
            return data[i], i + 1
        i += 1                                  # a stuffed zero: no marker


def jpeg_size(data: bytes) -> tuple[int, int]:
    """(width, height) of the frame libjpeg will decode, from the header alone; ImageError when
    libjpeg would refuse the header or it ends before the first scan."""
    if len(data) < 4 or data[0] != 0xFF or data[1] != _SOI:
        raise ImageError("not a JPEG (it does not start with the start-of-image marker FF D8)")
    i, size = 2, None
    while True:
        marker, i = _next_marker(data, i)
        if marker in _STANDALONE:
            continue
        if marker == _SOI:
            raise ImageError("the JPEG has a second start-of-image marker before its first scan")
        if marker == _EOI:
            raise ImageError("the JPEG ends (EOI) before its first scan")
        if marker in _UNSUPPORTED_SOF:
            raise ImageError(f"the JPEG's frame type (marker FF {marker:02X}) is not supported by the decoder")
        if marker not in _SOF_MARKERS and marker not in _SEGMENTS and marker != _SOS:
            raise ImageError(f"unknown JPEG marker FF {marker:02X}")
        if i + 2 > len(data):
            raise ImageError("the JPEG ends inside a marker segment")
        length = (data[i] << 8) | data[i + 1]
        if marker == _SOS:
            if size is None:
                raise ImageError("the JPEG's first scan comes before any frame header")
            return size
        if marker in _SOF_MARKERS:
            if size is not None:
                raise ImageError("the JPEG has two frame headers (SOF markers)")
            size = _frame_header(data, i, length)
        elif length < 2 and marker in _TABLES:
            raise ImageError(f"the JPEG's marker FF {marker:02X} has a bad length {length}")
        i += max(length, 2)


def _frame_header(data: bytes, i: int, length: int) -> tuple[int, int]:
    if i + 8 > len(data):
        raise ImageError("the JPEG ends inside its frame header")
    height, width, components = struct.unpack(">HHB", data[i + 3:i + 8])
    if not height or not width or not 1 <= components <= 4:
        raise ImageError(f"the JPEG's frame header declares {width}x{height} pixels, {components} components")
    if length != 8 + 3 * components:
        raise ImageError(f"the JPEG's frame header length {length} does not match its {components} components")
    return width, height


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR, which libpng reads first; ImageError when it is not there."""
    if len(data) < 24 or data[:8] != PNG_SIGNATURE or data[12:16] != b"IHDR":
        raise ImageError("not a PNG with an IHDR chunk first")
    width, height = struct.unpack(">II", data[16:24])
    if not width or not height:
        raise ImageError(f"the PNG declares {width}x{height} pixels")
    return width, height


def pnm_size(data: bytes) -> tuple[int, int]:
    """(width, height) of a binary or ASCII PGM/PPM/PBM (P1..P6) header; ImageError otherwise."""
    if len(data) < 3 or data[0:1] != b"P" or data[1:2] not in b"123456":
        raise ImageError("not a PNM image")
    numbers: list[int] = []
    i = 2
    while len(numbers) < 2:
        while i < len(data) and (data[i] in b" \t\r\n\v\f" or data[i] == 0x23):
            if data[i] == 0x23:                      # a comment runs to the end of its line
                while i < len(data) and data[i] not in b"\r\n":
                    i += 1
            else:
                i += 1
        start = i
        while i < len(data) and 0x30 <= data[i] <= 0x39 and i - start < 10:
            i += 1
        if i == start or (i < len(data) and 0x30 <= data[i] <= 0x39):
            raise ImageError("the PNM header has no usable width and height")
        numbers.append(int(data[start:i]))
    width, height = numbers
    if not width or not height:
        raise ImageError(f"the PNM declares {width}x{height} pixels")
    return width, height


def tiff_size(data: bytes) -> tuple[int, int]:
    """(width, height) of a classic TIFF's first directory; ImageError otherwise."""
    order = {b"II": "<", b"MM": ">"}.get(data[:2])
    if order is None or len(data) < 8 or struct.unpack(order + "H", data[2:4])[0] != 42:
        raise ImageError("not a classic TIFF (BigTIFF is not read)")
    offset = struct.unpack(order + "I", data[4:8])[0]
    if offset + 2 > len(data):
        raise ImageError("the TIFF's first directory lies past its end")
    count = struct.unpack(order + "H", data[offset:offset + 2])[0]
    found: dict[int, int] = {}
    for k in range(count):
        entry = data[offset + 2 + 12 * k: offset + 14 + 12 * k]
        if len(entry) < 12:
            raise ImageError("the TIFF's first directory is cut off")
        tag, kind, n = struct.unpack(order + "HHI", entry[:8])
        if tag not in (256, 257):
            continue
        if tag in found or n != 1 or kind not in (3, 4):
            raise ImageError("the TIFF's width or height tag is repeated or not one number")
        found[tag] = struct.unpack(order + ("H" if kind == 3 else "I"), entry[8:10] if kind == 3 else entry[8:12])[0]
    if set(found) != {256, 257} or not found[256] or not found[257]:
        raise ImageError("the TIFF's first directory has no usable width and height")
    return found[256], found[257]


def image_size(data: bytes) -> tuple[str, int, int]:
    """(format, width, height) from the header, without decoding: "jpeg", "png", "pnm" or "tiff";
    ImageError for another format or a header the decoder would not read."""
    if data[:8] == PNG_SIGNATURE:
        return ("png", *png_size(data))
    if data[:2] == b"\xff\xd8":
        return ("jpeg", *jpeg_size(data))
    if data[:1] == b"P":
        return ("pnm", *pnm_size(data))
    if data[:2] in (b"II", b"MM"):
        return ("tiff", *tiff_size(data))
    raise ImageError("not a JPEG, PNG, PNM or TIFF image")


def decode_image(data: bytes | bytearray | memoryview | np.ndarray, *, flags: int | None = None,
                 max_pixels: int = MAX_IMAGE_PIXELS, what: str = "image",
                 formats: tuple[str, ...] = ("jpeg", "png")) -> np.ndarray:
    """JPEG or PNG (or another of ``formats``) bytes -> the decoded array, as ``cv2.imdecode(data, flags)`` gives it (BGR for the
    default ``IMREAD_COLOR``); ImageError (a ValueError) naming ``what`` when the header declares more
    than ``max_pixels`` pixels, is not one the decoder would read, or the data do not decode."""
    raw = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)
    try:
        fmt, width, height = image_size(raw)
    except ImageError as exc:
        raise ImageError(f"{what} ({len(raw)} bytes): {exc}") from None
    if fmt not in formats:
        raise ImageError(f"{what} ({len(raw)} bytes) is {fmt.upper()}, not {' or '.join(f.upper() for f in formats)}")
    if width * height > max_pixels:
        raise ImageError(f"{what} ({len(raw)} bytes) declares {width}x{height} pixels; at most "
                         f"{max_pixels / 1e6:g} MP are decoded")
    try:
        image = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR if flags is None else flags)
    except cv2.error as exc:
        raise ImageError(f"{what} ({len(raw)} bytes) does not decode: {str(exc).strip().splitlines()[-1]}") from None
    if image is None:
        raise ImageError(f"{what} ({len(raw)} bytes) is not a decodable {fmt.upper()}")
    return image


def read_image(path: str | os.PathLike[str], *, flags: int | None = None, max_pixels: int = MAX_IMAGE_PIXELS,
               what: str = "image", formats: tuple[str, ...] = ("jpeg", "png")) -> np.ndarray:
    """An image file (JPEG or PNG, or another of ``formats``), decoded through :func:`decode_image`;
    ImageError naming the file."""
    p = pathlib.Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_IMAGE_BYTES:
            raise ImageError(f"{what} {str(p)!r} is {size / 1e6:.0f} MB; at most {MAX_IMAGE_BYTES >> 20} MiB are read")
        data = p.read_bytes()
    except OSError as exc:
        raise ImageError(f"cannot read {what} {str(p)!r}: {exc.strerror or exc}") from None
    return decode_image(data, flags=flags, max_pixels=max_pixels, what=f"{what} {str(p)!r}", formats=formats)


def try_read_image(path: str | os.PathLike[str], *, flags: int | None = None, max_pixels: int = MAX_IMAGE_PIXELS,
                   formats: tuple[str, ...] = ("jpeg", "png")) -> np.ndarray | None:
    """:func:`read_image`, or None where it refuses (as ``cv2.imread`` gives None for a file it cannot read)."""
    try:
        return read_image(path, flags=flags, max_pixels=max_pixels, formats=formats)
    except ImageError:
        return None
