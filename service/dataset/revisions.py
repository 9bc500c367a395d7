"""Label revisions of a session: rewrite its labels keeping the previous ones, and undo that.

The one home of "replace a session's label files (``views/*/labels.json``, the previews and
object crops drawn from them, ``dataset.json``) as one revision" and of "undo the last revision".
Layout (docs/dataset.md)::

    <session>/revisions/<NNNN>/revision.json   number, reason, UTC time, every file it replaced
    <session>/revisions/<NNNN>/files/<path>    the file as it was before (paths relative to the session)

A revision folder is written completely (temp folder, fsync, rename) *before* any label file is
touched; the new files are then each written atomically, ``dataset.json`` last. So after a crash in
between, :func:`undo_last` still restores every file of the previous labels. Both take the
session's ``.lock`` (a session a writer has open is refused with a DatasetError).
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import pathlib
import shutil
import threading
from collections.abc import Mapping
from dataclasses import dataclass

from labelbot.service.dataset.atomic import TEMP_PREFIX, DatasetError, atomic_write_bytes, atomic_write_json, fsync_dir
from labelbot.service.dataset.session import INDEX, Session, lock_session, unlock_session

__all__ = ["REVISIONS", "REWRITES", "Revision", "list_revisions", "original_bytes", "original_session", "rewrite_labels",
           "undo_last"]

REVISIONS = "revisions"
# Held by every background rewriter of this process (the live relabel, the dataset's completion) from
# reading a session to writing its revision, so one never writes labels computed from files the
# other has replaced meanwhile (the session's .lock keeps other processes out).
REWRITES = threading.RLock()
_FILE = "revision.json"
_FORMAT = "labelbot-revision"


@dataclass(frozen=True)
class Revision:
    """One kept set of previous labels: ``files`` maps each path it replaced (relative to the
    session) to whether that file existed before (False: the revision added it; undo removes it)."""

    number: int
    reason: str
    at: str                          # UTC, 2026-12-15T03:15:00Z
    files: Mapping[str, bool]
    path: pathlib.Path

    def to_json(self) -> dict:
        return {"format": _FORMAT, "version": 1, "number": self.number, "reason": self.reason, "at": self.at,
                "files": dict(self.files)}


def _checked(session: pathlib.Path, rel: str) -> pathlib.Path:
    parts = pathlib.PurePosixPath(rel).parts
    if (not rel or os.path.isabs(rel) or ".." in parts or parts[0] == REVISIONS
            or any(p.startswith(TEMP_PREFIX) for p in parts) or parts[-1] == ".lock"):
        raise DatasetError(f"{rel!r} is not a label file of the session")
    path = session / rel
    if not path.resolve().is_relative_to(session.resolve()):
        raise DatasetError(f"{rel!r} points outside the session folder")
    return path


def list_revisions(session_dir: str | os.PathLike) -> list[Revision]:
    """The session's revisions, oldest first (none: an empty list)."""
    root = pathlib.Path(session_dir) / REVISIONS
    out: list[Revision] = []
    if not root.is_dir():
        return out
    for entry in sorted(root.iterdir()):
        if not (entry.is_dir() and entry.name.isdigit()):
            continue
        try:
            data = json.loads((entry / _FILE).read_text(encoding="utf-8"))
            out.append(Revision(int(data["number"]), str(data["reason"]), str(data["at"]),
                                {str(k): bool(v) for k, v in data["files"].items()}, entry))
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise DatasetError(f"{entry / _FILE} is unreadable: {exc}") from None
    return out


def _ordered(files: Mapping[str, object]) -> list[str]:
    """Every path, dataset.json last (the index is what readers go by)."""
    return sorted(files, key=lambda rel: (rel == INDEX, rel))


def rewrite_labels(session_dir: str | os.PathLike, files: Mapping[str, bytes | None], reason: str,
                   now: _dt.datetime | None = None, lock_held: bool = False) -> Revision:
    """Replaces ``files`` (path relative to the session -> new content, None = remove) as one new
    revision that keeps every previous file; returns it. Raises DatasetError: a running writer holds
    the session or a path is not the session's (nothing changed); the disk filled up while the
    previous files were kept (nothing changed, no revision) or while the new ones were written (the
    revision is there: :func:`undo_last` restores every file). ``lock_held``: the caller is the
    session's own open writer (it holds the ``.lock``), as the final refit at the scan's end is."""
    session = pathlib.Path(session_dir)
    if not (session / INDEX).is_file():
        raise DatasetError(f"{session} is not a labelbot session (no {INDEX})")
    targets = {rel: _checked(session, rel) for rel in files}
    fd = None if lock_held else lock_session(session)
    try:
        previous = list_revisions(session)
        number = (previous[-1].number if previous else 0) + 1
        root = session / REVISIONS
        root.mkdir(exist_ok=True)
        final = root / f"{number:04d}"
        tmp = root / f"{TEMP_PREFIX}{number:04d}.{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        at = (now or _dt.datetime.now(_dt.UTC)).astimezone(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        existed = {rel: path.is_file() for rel, path in targets.items()}
        revision = Revision(number, str(reason), at, existed, final)
        try:
            for rel, path in targets.items():
                if existed[rel]:
                    kept = tmp / "files" / rel
                    kept.parent.mkdir(parents=True, exist_ok=True)
                    atomic_write_bytes(kept, path.read_bytes())
            tmp.mkdir(parents=True, exist_ok=True)
            atomic_write_json(tmp / _FILE, revision.to_json())
            fsync_dir(tmp)
            os.rename(tmp, final)
            fsync_dir(root)
        except OSError as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            raise DatasetError(f"could not keep the previous labels in {final}: {exc.strerror or exc}") from exc
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        _apply(targets, {rel: files[rel] for rel in files})
        return revision
    finally:
        if fd is not None:
            unlock_session(session, fd)


def _apply(targets: Mapping[str, pathlib.Path], contents: Mapping[str, bytes | None]) -> None:
    for rel in _ordered(targets):
        data, path = contents[rel], targets[rel]
        try:
            if data is None:
                path.unlink(missing_ok=True)
                fsync_dir(path.parent)
            else:
                atomic_write_bytes(path, data)
        except OSError as exc:
            raise DatasetError(f"could not write {path}: {exc.strerror or exc}") from exc


def undo_last(session_dir: str | os.PathLike) -> Revision:
    """Restores the files the last revision replaced (removes those it added), then removes that
    revision; returns it. DatasetError when there is none or a writer holds the session."""
    session = pathlib.Path(session_dir)
    if not (session / INDEX).is_file():
        raise DatasetError(f"{session} is not a labelbot session (no {INDEX})")
    fd = lock_session(session)
    try:
        revisions = list_revisions(session)
        if not revisions:
            raise DatasetError(f"{session} has no label revision to undo")
        last = revisions[-1]
        targets = {rel: _checked(session, rel) for rel in last.files}
        contents: dict[str, bytes | None] = {}
        for rel, existed in last.files.items():
            if existed:
                kept = last.path / "files" / rel
                try:
                    contents[rel] = kept.read_bytes()
                except OSError as exc:
                    raise DatasetError(f"revision {last.number}: {kept} is unreadable ({exc.strerror or exc})") \
                        from exc
            else:
                contents[rel] = None
        _apply(targets, contents)
        doomed = last.path.with_name(f"{TEMP_PREFIX}undone-{last.path.name}")
        os.rename(last.path, doomed)
        fsync_dir(last.path.parent)
        shutil.rmtree(doomed, ignore_errors=True)
        return last
    finally:
        unlock_session(session, fd)


def original_bytes(session_dir: str | os.PathLike, rel: str) -> bytes | None:
    """A file as it was before the session's first revision that replaced it (the labels the service
    wrote); the current file when no revision touched it; None when it did not exist then."""
    session = pathlib.Path(session_dir)
    for rev in list_revisions(session):
        if rel in rev.files:
            return (rev.path / "files" / rel).read_bytes() if rev.files[rel] else None
    path = _checked(session, rel)
    return path.read_bytes() if path.is_file() else None


def original_file(session_dir: str | pathlib.Path, rel: str) -> pathlib.Path:
    """Where the session's file ``rel`` (e.g. ``objects/<id>.json``) is as the service wrote it, before
    its first revision: the kept copy when a revision changed it, else the file itself."""
    session_dir = pathlib.Path(session_dir)
    for rev in list_revisions(session_dir):
        if rel in rev.files:        # the first revision that touched it kept what was there
            if not rev.files[rel]:
                raise FileNotFoundError(f"{session_dir / rel}: the scan did not write it (revision {rev.path.name} did)")
            return rev.path / "files" / rel
    return session_dir / rel


def original_session(session: Session) -> Session:
    """The session as the service wrote it, before its first revision (read-only: each view's
    ``labels()`` and pose, and the objects, from the kept files; unchanged parts as they are)."""
    import dataclasses

    from labelbot.service.dataset.session import _matrix, _parse_objects
    first: dict[str, pathlib.Path] = {}
    for rev in list_revisions(session.path):
        for rel, existed in rev.files.items():
            if existed and rel not in first:
                first[rel] = rev.path / "files" / rel
    if not first:
        return session
    index = session.index
    if INDEX in first:
        index = json.loads(first[INDEX].read_text(encoding="utf-8"))
    poses = {str(v.get("id")): v.get("T_world_camera") for v in index.get("views", []) if isinstance(v, dict)}
    views = []
    for v in session.views:
        kept = first.get(f"views/{v.id}/labels.json")
        T = _matrix(poses[v.id], (4, 4), f"view {v.id} T_world_camera") if v.id in poses else v.T_world_camera
        views.append(dataclasses.replace(v, labels_path=kept or v.labels_path, T_world_camera=T))
    return dataclasses.replace(session, views=views, index=index, objects=_parse_objects(index, session.path))
