"""Atomic file writes: a reader sees either the old file or the complete new one, never a part.

Every write goes to a temp file in the target's folder (same file system, so the rename
is atomic), is flushed and fsynced, then ``os.replace``-d over the target; the folder is
fsynced so the rename itself survives a power cut. On any error the temp file is removed
and the target is untouched. A full disk (ENOSPC) or quota (EDQUOT) becomes a
:class:`DatasetError` that names the file.
"""
from __future__ import annotations

import contextlib
import errno
import json
import os
import pathlib
import secrets
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from typing import TypeAlias

    import numpy as np
    from typing_extensions import Buffer

    # bytes, bytearray, memoryview or a contiguous numpy array (numpy's stubs give arrays the
    # buffer protocol only from Python 3.12 on)
    BytesLike: TypeAlias = Buffer | np.ndarray

TEMP_PREFIX = ".tmp-"  # temp files and folders start with this; loaders ignore them


class DatasetError(Exception):
    """A dataset file or folder could not be written or read; the message names it."""


_NO_SPACE = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)}


def temp_path_for(path: pathlib.Path) -> pathlib.Path:
    """A unique hidden temp name next to ``path`` (same folder, so rename is atomic)."""
    return path.with_name(f"{TEMP_PREFIX}{path.name}.{os.getpid()}.{secrets.token_hex(4)}")


def fsync_dir(folder: str | os.PathLike) -> None:
    """Flush a folder's entries (new names, renames) to disk; a no-op where unsupported."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_all(fd: int, data: BytesLike) -> None:
    """Write every byte of ``data`` to ``fd`` with the low-level ``os.write`` (loops on short writes)."""
    view = memoryview(data).cast("B")  # type: ignore[arg-type]  # numpy's stubs give ndarray __buffer__ only from Python 3.12; arrays are buffers on 3.11 too
    while view.nbytes:
        n = os.write(fd, view)
        view = view[n:]


class _RawWriter:
    """The minimal file object handed out by :func:`atomic_writer` (``write`` and ``tell``)."""

    def __init__(self, fd: int) -> None:
        self._fd = fd
        self._pos = 0

    def write(self, data: BytesLike) -> int:
        """Write bytes-like ``data`` (bytes, bytearray, memoryview, contiguous numpy array)."""
        n = memoryview(data).nbytes  # type: ignore[arg-type]  # numpy's stubs give ndarray __buffer__ only from Python 3.12; arrays are buffers on 3.11 too
        _write_all(self._fd, data)
        self._pos += n
        return n

    def tell(self) -> int:
        return self._pos


def _as_dataset_error(exc: OSError, path: pathlib.Path) -> DatasetError:
    if exc.errno in _NO_SPACE:
        return DatasetError(f"no space left on the device while writing {path} ({exc.strerror or exc})")
    return DatasetError(f"could not write {path}: {exc.strerror or exc}")


@contextlib.contextmanager
def atomic_writer(path: str | os.PathLike) -> Iterator[_RawWriter]:
    """Context manager yielding a binary writer; on a clean exit the file appears at ``path``.

    If the block raises, the temp file is removed and ``path`` keeps its old content (or
    stays absent). OS errors are re-raised as :class:`DatasetError` naming ``path``.
    """
    target = pathlib.Path(path)
    tmp = temp_path_for(target)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except OSError as exc:
        raise _as_dataset_error(exc, target) from exc
    try:
        try:
            yield _RawWriter(fd)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise _as_dataset_error(exc, target) from exc
        raise
    fsync_dir(target.parent)


def atomic_write_bytes(path: str | os.PathLike, data: BytesLike) -> None:
    """Write bytes-like ``data`` to ``path`` atomically."""
    with atomic_writer(path) as f:
        f.write(data)


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically (UTF-8 by default)."""
    atomic_write_bytes(path, text.encode(encoding))


def atomic_write_json(path: str | os.PathLike, value: Any, indent: int | None = 1) -> None:
    """Write ``value`` as JSON atomically. NaN/inf are refused (JSON has no such numbers)."""
    try:
        text = json.dumps(value, indent=indent, ensure_ascii=False, allow_nan=False)
    except ValueError as exc:
        raise DatasetError(f"{path}: value is not valid JSON ({exc})") from exc
    atomic_write_text(path, text + "\n")
