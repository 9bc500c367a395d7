"""Binary little-endian PLY point clouds: a fast writer and a reader for vertex-only files.

The writer packs ``x y z`` (float32, metres) and optionally ``red green blue`` (uint8) into
one numpy structured array and writes it with a single call, atomically. The frame the
points are in is the caller's business (labelbot stores clouds in the camera frame).
"""
from __future__ import annotations

import os
import pathlib

import numpy as np

from labelbot.service.dataset.atomic import DatasetError, atomic_writer

# PLY scalar type names -> little-endian numpy dtypes
_PLY_TYPES: dict[str, str] = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "<i2", "int16": "<i2", "ushort": "<u2", "uint16": "<u2",
    "int": "<i4", "int32": "<i4", "uint": "<u4", "uint32": "<u4",
    "float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8",
}


def _vertex_dtype(with_colors: bool) -> np.dtype:
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if with_colors:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    return np.dtype(fields)


def ply_header(n_points: int, with_colors: bool, comment: str | None = None) -> bytes:
    """The ASCII header of a binary little-endian vertex PLY."""
    lines = ["ply", "format binary_little_endian 1.0"]
    if comment:
        lines.append("comment " + " ".join(comment.split()))
    lines += [f"element vertex {n_points}", "property float x", "property float y", "property float z"]
    if with_colors:
        lines += ["property uchar red", "property uchar green", "property uchar blue"]
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def pack_vertices(points_m: np.ndarray, colors_rgb: np.ndarray | None = None) -> np.ndarray:
    """Points (N,3) and optional colors (N,3) uint8 as one packed structured array."""
    pts = np.asarray(points_m)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    if colors_rgb is not None:
        cols = np.asarray(colors_rgb)
        if cols.shape != pts.shape:
            raise ValueError(f"colors must have the points' shape {pts.shape}, got {cols.shape}")
        if cols.dtype != np.uint8:
            raise ValueError(f"colors must be uint8, got {cols.dtype}")
    vertices = np.empty(pts.shape[0], dtype=_vertex_dtype(colors_rgb is not None))
    vertices["x"], vertices["y"], vertices["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    if colors_rgb is not None:
        vertices["red"], vertices["green"], vertices["blue"] = cols[:, 0], cols[:, 1], cols[:, 2]
    return vertices


def write_ply(path: str | os.PathLike, points_m: np.ndarray, colors_rgb: np.ndarray | None = None,
              comment: str | None = None) -> None:
    """Write a binary little-endian PLY atomically: vertex ``x y z`` float32 [+ ``red green blue`` uint8]."""
    vertices = pack_vertices(points_m, colors_rgb)
    with atomic_writer(path) as f:
        f.write(ply_header(vertices.shape[0], colors_rgb is not None, comment))
        if vertices.size:
            f.write(vertices.view(np.uint8))


def read_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a binary little-endian vertex-only PLY (as written here, or by open3d).

    Returns ``points (N,3) float32`` and ``colors (N,3) uint8`` (``None`` without colors).
    Anything else (ASCII, big-endian, faces, lists, truncated data) is a :class:`DatasetError`.
    """
    path = pathlib.Path(path)
    data = path.read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise DatasetError(f"{path}: not a PLY file (no 'ply' magic or 'end_header')")
    body_start = data.index(b"\n", end) + 1
    header = data[:end].decode("ascii", errors="replace").splitlines()
    n_vertices, fields, element = None, [], None
    for line in header[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if words[1:2] != ["binary_little_endian"]:
                raise DatasetError(f"{path}: only binary_little_endian PLY is supported, got {' '.join(words[1:])}")
        elif words[0] == "element":
            element = words[1]
            if element != "vertex":
                raise DatasetError(f"{path}: only vertex elements are supported, found '{element}'")
            n_vertices = int(words[2])
        elif words[0] == "property":
            if words[1] == "list" or words[1] not in _PLY_TYPES:
                raise DatasetError(f"{path}: unsupported property '{line.strip()}'")
            fields.append((words[2], _PLY_TYPES[words[1]]))
    if n_vertices is None:
        raise DatasetError(f"{path}: no 'element vertex' in the header")
    dtype = np.dtype(fields)
    needed = n_vertices * dtype.itemsize
    if len(data) - body_start < needed:
        raise DatasetError(f"{path}: truncated, {len(data) - body_start} of {needed} data bytes")
    vertices = np.frombuffer(data, dtype=dtype, count=n_vertices, offset=body_start)
    names = dtype.names or ()
    if not {"x", "y", "z"} <= set(names):
        raise DatasetError(f"{path}: vertex has no x y z properties")
    points = np.stack([vertices["x"], vertices["y"], vertices["z"]], axis=1).astype(np.float32)
    colors = None
    if {"red", "green", "blue"} <= set(names):
        colors = np.stack([vertices["red"], vertices["green"], vertices["blue"]], axis=1).astype(np.uint8)
    return points, colors
