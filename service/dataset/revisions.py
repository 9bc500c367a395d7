"""Label revisions of a session: rewrite its labels keeping the previous ones, and undo that.

The one home of "replace a session's label files (``views/*/labels.json``, the previews and
object crops drawn from them, ``dataset.json``) as one revision" and of "undo the last revision".
Layout (docs/dataset.md)::

    <session>/revisions/<NNNN>/revision.json   number, reason, UTC time, every file it replaced and the
                                               content hash of what each was before
    <session>/revisions/objects/<sha256>       each distinct previous content, once (content-addressed)
    <session>/revisions/<NNNN>/files/<path>    the file as it was before (revisions written before the
                                               objects store; still read)

A revision keeps only what changes: a file whose new content is the one it has is not rewritten
nor kept, and a previous content kept already (an alternating pair of trajectories) is not stored
again. The revision (its objects first, then its folder: temp folder, fsync, rename) is complete
*before* any label file is touched; the new files are then each written atomically, ``dataset.json``
last, and the revision is marked applied. So after a crash or a full disk in between,
:func:`undo_last` still restores every file of the previous labels, and :func:`roll_back_unapplied`
(``labelbot repair``, the service's start-up repair) does it by itself. Both take the session's
``.lock`` (a session a writer has open is refused with a DatasetError).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import json
import os
import pathlib
import shutil
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field

from labelbot.service.dataset.atomic import TEMP_PREFIX, DatasetError, atomic_write_bytes, atomic_write_json, fsync_dir
from labelbot.service.dataset.session import INDEX, Session, _matrix, _parse_objects, lock_session, unlock_session

__all__ = ["REVISIONS", "REWRITES", "Revision", "list_revisions", "original_bytes", "original_session",
           "rewrite_labels", "roll_back_unapplied", "undo_last"]

REVISIONS = "revisions"
OBJECTS = "objects"              # revisions/objects/<sha256>: the kept contents
# Held by every background rewriter of this process (the live relabel, the dataset's completion) from
# reading a session to writing its revision, so one never writes labels computed from files the
# other has replaced meanwhile (the session's .lock keeps other processes out).
REWRITES = threading.RLock()
_FILE = "revision.json"
_FORMAT = "labelbot-revision"


@dataclass(frozen=True)
class Revision:
    """One kept set of previous labels: ``files`` maps each path it replaced (relative to the
    session) to whether that file existed before (False: the revision added it; undo removes it);
    ``blobs`` maps each that existed to the hash of its kept content (empty: kept in ``files/``, as
    revisions before the objects store). ``applied``: its new files were all written."""

    number: int
    reason: str
    at: str                          # UTC, 2026-12-15T03:15:00Z
    files: Mapping[str, bool]
    path: pathlib.Path
    blobs: Mapping[str, str] = field(default_factory=dict)
    applied: bool = True

    def to_json(self) -> dict:
        return {"format": _FORMAT, "version": 1, "number": self.number, "reason": self.reason, "at": self.at,
                "files": dict(self.files), "blobs": dict(self.blobs), "applied": self.applied}

    def kept(self, rel: str) -> pathlib.Path:
        """Where the content ``rel`` had before this revision is kept."""
        sha = self.blobs.get(rel)
        return self.path.parent / OBJECTS / sha if sha else self.path / "files" / rel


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
        if not (entry.is_dir() and entry.name.isascii() and entry.name.isdigit()):
            continue
        try:
            data = json.loads((entry / _FILE).read_text(encoding="utf-8"))
            blobs = data.get("blobs") or {}
            if not all(isinstance(v, str) and len(v) == 64 and v.isalnum() for v in blobs.values()):
                raise ValueError("a kept content's name is not a sha256")
            out.append(Revision(int(data["number"]), str(data["reason"]), str(data["at"]),
                                {str(k): bool(v) for k, v in data["files"].items()}, entry,
                                {str(k): str(v) for k, v in blobs.items()}, bool(data.get("applied", True))))
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise DatasetError(f"{entry / _FILE} is unreadable: {exc}") from None
    return out


def _store(root: pathlib.Path, data: bytes) -> str:
    """Keeps ``data`` in ``root/objects/`` under its sha256 (once); returns the hash."""
    sha = hashlib.sha256(data).hexdigest()
    path = root / OBJECTS / sha
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, data)
    return sha


def _collect_garbage(root: pathlib.Path) -> None:
    """Removes kept contents no revision refers to (after an undo, or a revision never completed)."""
    objects = root / OBJECTS
    if not objects.is_dir():
        return
    wanted = {sha for rev in list_revisions(root.parent) for sha in rev.blobs.values()}
    for path in objects.iterdir():
        if path.name not in wanted:
            path.unlink(missing_ok=True)
    if not any(objects.iterdir()):
        objects.rmdir()


def _ordered(files: Mapping[str, object]) -> list[str]:
    """Every path, dataset.json last (the index is what readers go by)."""
    return sorted(files, key=lambda rel: (rel == INDEX, rel))


def rewrite_labels(session_dir: str | os.PathLike, files: Mapping[str, bytes | None], reason: str,
                   now: _dt.datetime | None = None, lock_held: bool = False) -> Revision:
    """Replaces ``files`` (path relative to the session -> new content, None = remove) as one new
    revision that keeps every previous file that changes; returns it. Raises DatasetError: a running
    writer holds the session or a path is not the session's (nothing changed); the disk filled up
    while the previous files were kept (nothing changed, no revision) or while the new ones were
    written (the revision is there: the message says how many were written and that ``labelbot
    relabel SESSION --undo`` restores every file). ``lock_held``: the caller is the session's own
    open writer (it holds the ``.lock``), as the final refit at the scan's end is."""
    session = pathlib.Path(session_dir)
    if not (session / INDEX).is_file():
        raise DatasetError(f"{session} is not a labelbot session (no {INDEX})")
    targets = {rel: _checked(session, rel) for rel in files}
    fd = None if lock_held else lock_session(session)
    try:
        current = {rel: path.read_bytes() if path.is_file() else None for rel, path in targets.items()}
        changed = {rel: files[rel] for rel in targets if files[rel] != current[rel]}
        revision = _keep_previous(session, {rel: current[rel] for rel in changed}, reason, now)
        _apply(session, {rel: targets[rel] for rel in changed}, changed)
        revision = _mark_applied(revision)
        return revision
    finally:
        if fd is not None:
            unlock_session(session, fd)


def _keep_previous(session: pathlib.Path, previous: Mapping[str, bytes | None], reason: str,
                   now: _dt.datetime | None) -> Revision:
    """Writes the revision that keeps ``previous`` (None: the file did not exist), complete before
    anything is replaced; DatasetError (and no revision) if that fails."""
    revisions = list_revisions(session)
    number = (revisions[-1].number if revisions else 0) + 1
    root = session / REVISIONS
    final = root / f"{number:04d}"
    tmp = root / f"{TEMP_PREFIX}{number:04d}.{os.getpid()}"
    at = (now or _dt.datetime.now(_dt.UTC)).astimezone(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    try:
        root.mkdir(exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        blobs = {rel: _store(root, data) for rel, data in previous.items() if data is not None}
        revision = Revision(number, str(reason), at, {rel: data is not None for rel, data in previous.items()},
                            final, blobs, applied=False)
        tmp.mkdir(parents=True, exist_ok=True)
        atomic_write_json(tmp / _FILE, revision.to_json())
        fsync_dir(tmp)
        if blobs:
            fsync_dir(root / OBJECTS)
        os.rename(tmp, final)
        fsync_dir(root)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise DatasetError(f"could not keep the previous labels in {final}: {exc.strerror or exc}; nothing was "
                           "changed") from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return revision


def _mark_applied(revision: Revision) -> Revision:
    done = dataclasses.replace(revision, applied=True)
    try:
        atomic_write_json(revision.path / _FILE, done.to_json())
    except (OSError, DatasetError):
        return revision            # the labels are all written; repair would roll them back: say nothing
    return done


def _apply(session: pathlib.Path, targets: Mapping[str, pathlib.Path], contents: Mapping[str, bytes | None],
           undoing: bool = False) -> None:
    done = 0
    for rel in _ordered(targets):
        data, path = contents[rel], targets[rel]
        try:
            if data is None:
                path.unlink(missing_ok=True)
                fsync_dir(path.parent)
            else:
                atomic_write_bytes(path, data)
        except OSError as exc:
            if undoing:
                raise DatasetError(f"could not restore {path}: {exc.strerror or exc}; {done} of {len(targets)} "
                                   "files restored (the revision is kept: run the undo again)") from exc
            raise DatasetError(f"could not write {path}: {exc.strerror or exc}; {done} of {len(targets)} files "
                               f"were rewritten: `labelbot relabel {session} --undo` restores the previous labels"
                               ) from exc
        done += 1


def undo_last(session_dir: str | os.PathLike, lock_held: bool = False) -> Revision:
    """Restores the files the last revision replaced (removes those it added), then removes that
    revision; returns it. DatasetError when there is none or a writer holds the session."""
    session = pathlib.Path(session_dir)
    if not (session / INDEX).is_file():
        raise DatasetError(f"{session} is not a labelbot session (no {INDEX})")
    fd = None if lock_held else lock_session(session)
    try:
        revisions = list_revisions(session)
        if not revisions:
            raise DatasetError(f"{session} has no label revision to undo")
        last = revisions[-1]
        targets = {rel: _checked(session, rel) for rel in last.files}
        contents: dict[str, bytes | None] = {}
        for rel, existed in last.files.items():
            if existed:
                kept = last.kept(rel)
                try:
                    contents[rel] = kept.read_bytes()
                except OSError as exc:
                    raise DatasetError(f"revision {last.number}: {kept} is unreadable ({exc.strerror or exc})") \
                        from exc
            else:
                contents[rel] = None
        _apply(session, targets, contents, undoing=True)
        doomed = last.path.with_name(f"{TEMP_PREFIX}undone-{last.path.name}")
        os.rename(last.path, doomed)
        fsync_dir(last.path.parent)
        shutil.rmtree(doomed, ignore_errors=True)
        _collect_garbage(last.path.parent)
        return last
    finally:
        if fd is not None:
            unlock_session(session, fd)


def roll_back_unapplied(session_dir: str | os.PathLike) -> Revision | None:
    """A relabel a crash or a full disk stopped half way (its revision not marked applied) is undone,
    so the session holds its previous labels again; kept contents no revision refers to are removed.
    Returns the revision rolled back, or None. The caller holds the session's ``.lock``."""
    session = pathlib.Path(session_dir)
    revisions = list_revisions(session)
    rolled = undo_last(session, lock_held=True) if revisions and not revisions[-1].applied else None
    if (session / REVISIONS).is_dir():
        _collect_garbage(session / REVISIONS)
    return rolled


def original_bytes(session_dir: str | os.PathLike, rel: str) -> bytes | None:
    """A file as it was before the session's first revision that replaced it (the labels the service
    wrote); the current file when no revision touched it; None when it did not exist then."""
    session = pathlib.Path(session_dir)
    for rev in list_revisions(session):
        if rel in rev.files:
            return rev.kept(rel).read_bytes() if rev.files[rel] else None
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
            return rev.kept(rel)
    return session_dir / rel


def original_session(session: Session) -> Session:
    """The session as the service wrote it, before its first revision (read-only: each view's
    ``labels()`` and pose, and the objects, from the kept files; unchanged parts as they are)."""

    first: dict[str, pathlib.Path] = {}
    for rev in list_revisions(session.path):
        for rel, existed in rev.files.items():
            if existed and rel not in first:
                first[rel] = rev.kept(rel)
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
