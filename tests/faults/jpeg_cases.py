"""Hostile JPEG headers, built from a real encoder's output, and the decoder's own view of them.

``python jpeg_cases.py`` (run by the tests in a process whose OpenCV may decode at most
``DECODER_LIMIT`` pixels, so a header the guard misreads costs an error, not gigabytes) reads
``[hex, ...]`` on stdin and prints, per case, what OpenCV's libjpeg decodes: ``[w, h]``, ``"big"``
(its header declares more than the limit) or ``null`` (it does not decode).
"""
from __future__ import annotations

import json
import random
import struct
import sys

import numpy as np

DECODER_LIMIT = 2_000_000


def real_jpeg(width: int = 64, height: int = 48, progressive: bool = False, seed: int = 0) -> bytes:
    import cv2
    rng = np.random.default_rng(seed)
    img = (rng.random((height, width, 3)) * 255).astype(np.uint8)
    params = [cv2.IMWRITE_JPEG_QUALITY, 80] + ([cv2.IMWRITE_JPEG_PROGRESSIVE, 1] if progressive else [])
    ok, buf = cv2.imencode(".jpg", img, params)
    assert ok
    return buf.tobytes()


def segment(marker: int, payload: bytes) -> bytes:
    return bytes([0xFF, marker]) + struct.pack(">H", len(payload) + 2) + payload


def sof(width: int, height: int, marker: int = 0xC0, components: int = 3) -> bytes:
    comps = b"".join(bytes([k + 1, 0x11, 0]) for k in range(components))
    return segment(marker, bytes([8]) + struct.pack(">HHB", height, width, components) + comps)


def markers(data: bytes) -> list[tuple[int, int, int]]:
    """(offset of FF, marker, segment end) of each marker up to SOS, walking by lengths (a clean file)."""
    out, i = [], 2
    while i + 4 <= len(data) and data[i] == 0xFF:
        m = data[i + 1]
        length = struct.unpack(">H", data[i + 2:i + 4])[0]
        out.append((i, m, i + 2 + length))
        if m == 0xDA:
            break
        i += 2 + length
    return out


def first(data: bytes, marker: int) -> tuple[int, int]:
    return next((start, end) for start, m, end in markers(data) if m == marker)


def insert_after_soi(data: bytes, *parts: bytes) -> bytes:
    return data[:2] + b"".join(parts) + data[2:]


def insert_before(data: bytes, marker: int, *parts: bytes) -> bytes:
    start, _ = first(data, marker)
    return data[:start] + b"".join(parts) + data[start:]


def with_fill(data: bytes, count: int = 2) -> bytes:
    """``count`` FF fill bytes before every marker after SOI (legal: libjpeg skips them)."""
    out, last = bytearray(data[:2]), 2
    for start, _m, _end in markers(data):
        out += data[last:start] + b"\xff" * count
        last = start
    return bytes(out + data[last:])


def set_size(data: bytes, width: int, height: int) -> bytes:
    """The same file with its frame header declaring ``width`` x ``height`` (a tiny bomb: the decoder
    allocates the declared size and fills what the data lacks)."""
    start, _ = next((s, e) for s, m, e in markers(data) if m in (0xC0, 0xC1, 0xC2))
    return data[:start + 5] + struct.pack(">HH", height, width) + data[start + 9:]


def set_marker(data: bytes, old: int, new: int) -> bytes:
    start, _ = first(data, old)
    return data[:start + 1] + bytes([new]) + data[start + 2:]


def issue_bomb(width: int = 6000, height: int = 6000) -> bytes:
    """The shape found in issue 27: one legal fill byte before the real frame header (``FF FF C0 00 11``),
    which a parser taking the second FF for a marker reads as a 0xC000-byte segment; 48 kB on, inside
    a comment segment libjpeg skips, a decoy 16x16 frame header is what that parser then reports."""
    data = set_size(real_jpeg(), width, height)
    start, end = first(data, 0xC0)
    jump_to = start + 2 + 0xC000                     # where the misreading parser lands
    payload_at = end + 1 + 4                         # the fill byte shifts everything by one
    decoy = sof(16, 16)
    payload = bytes(jump_to - payload_at) + decoy + bytes(16)
    return data[:start] + b"\xff" + data[start:end] + segment(0xFE, payload) + data[end:]


def named_cases() -> dict[str, bytes]:
    """Each shape the guard must read as libjpeg does (the sizes the decoder gives are checked)."""
    base = real_jpeg()
    prog = real_jpeg(progressive=True)
    decoy = segment(0xFE, sof(16, 16))
    cases = {
        "baseline": base,
        "progressive (SOF2)": prog,
        "fill bytes before every marker": with_fill(base),
        "fill bytes + a decoy frame header in a comment": with_fill(insert_after_soi(base, decoy)),
        "a decoy frame header in an APP segment": insert_after_soi(base, segment(0xE5, sof(16, 16))),
        "a decoy in a comment, progressive": with_fill(insert_after_soi(prog, decoy), 5),
        "junk bytes between segments": insert_before(base, 0xDB, b"\x00\x13\x37"),
        "a stuffed zero before a marker": insert_before(base, 0xDB, b"\xff\x00"),
        "RST and TEM markers in the header": insert_before(base, 0xDB, b"\xff\xd0\xff\x01"),
        "extended sequential (SOF1)": set_marker(base, 0xC0, 0xC1),
        "lossless (SOF3)": set_marker(base, 0xC0, 0xC3),
        "arithmetic (SOF9)": set_marker(base, 0xC0, 0xC9),
        "progressive arithmetic (SOF10)": set_marker(prog, 0xC2, 0xCA),
        "lossless arithmetic (SOF11)": set_marker(base, 0xC0, 0xCB),
        "differential (SOF5)": set_marker(base, 0xC0, 0xC5),
        "two frame headers, the small one first": insert_before(base, 0xC0, sof(16, 16)),
        "two frame headers, the real one first": insert_before(base, 0xC4, sof(16, 16)),
        "a frame header with a bad length": insert_after_soi(base, segment(0xC0, bytes([8]) + struct.pack(">HHB", 16, 16, 3))),
        "a comment of length 0": insert_before(base, 0xDB, b"\xff\xfe\x00\x00"),
        "a second SOI": insert_before(base, 0xDB, b"\xff\xd8"),
        "EOI before the scan": insert_before(base, 0xDB, b"\xff\xd9"),
        "an unknown marker": insert_before(base, 0xDB, segment(0x02, b"ab")),
        "the comment's length runs past the end": base[:first(base, 0xDB)[0]] + b"\xff\xfe\xff\xff" + b"x" * 40,
        "a 6000x6000 bomb behind fill bytes and a decoy": with_fill(insert_after_soi(set_size(base, 6000, 6000), decoy)),
        "the issue's bomb: a fill byte, a decoy 48 kB on in a comment": issue_bomb(),
        "a 30000x30000 bomb": set_size(base, 30000, 30000),
    }
    for cut in (3, 20, first(base, 0xC0)[0] + 6, first(base, 0xDA)[0] + 1):
        cases[f"truncated at byte {cut}"] = base[:cut]
    return cases


def mutated(rng: random.Random) -> bytes:
    """A random hostile variant: segments inserted (decoys, fill, junk, stray markers), bytes changed."""
    base = real_jpeg(rng.choice([8, 16, 40, 64]), rng.choice([8, 24, 48]), progressive=rng.random() < 0.4,
                     seed=rng.randrange(1000))
    parts = []
    for _ in range(rng.randint(0, 3)):
        kind = rng.randrange(6)
        if kind == 0:
            parts.append(segment(rng.choice([0xFE, 0xE0, 0xE1, 0xEF]), sof(rng.randint(1, 3000), rng.randint(1, 3000))))
        elif kind == 1:
            parts.append(sof(rng.randint(1, 3000), rng.randint(1, 3000), rng.choice(sorted({0xC0, 0xC1, 0xC2, 0xC9}))))
        elif kind == 2:
            parts.append(b"\xff" * rng.randint(1, 5))
        elif kind == 3:
            parts.append(bytes([0xFF, rng.choice([0xD0, 0x01, 0x00, 0xFF])]))
        elif kind == 4:
            parts.append(bytes(rng.randrange(256) for _ in range(rng.randint(1, 6))))
        else:
            parts.append(segment(0xFE, bytes(rng.randrange(256) for _ in range(rng.randint(0, 12)))))
    data = insert_before(base, 0xDB, *parts)
    if rng.random() < 0.5:
        data = with_fill(data, rng.randint(1, 4))
    data = bytearray(data)
    head = min(len(data), 120 + sum(map(len, parts)))        # about the header
    for _ in range(rng.randint(0, 3)):        # a few bytes of the header changed
        data[rng.randrange(2, head)] = rng.randrange(256)
    if rng.random() < 0.1:
        data = data[:rng.randrange(2, len(data))]
    return bytes(data)


def decoder_view(data: bytes) -> list[int] | str | None:
    import cv2
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    except cv2.error as exc:
        return "big" if "MAX_IMAGE" in str(exc) else None
    return None if img is None else [int(img.shape[1]), int(img.shape[0])]


if __name__ == "__main__":
    cases = json.loads(sys.stdin.read())
    print(json.dumps([decoder_view(bytes.fromhex(h)) for h in cases]))
