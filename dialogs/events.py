"""The contract between the dialog and the service: input events and output actions.

Every input carries ``stamp_s``, the time (seconds, data clock) of what it reports; the
dialog's notion of time comes only from these stamps, so a simulation can run faster or
slower than real time. Points are metres in the color camera optical frame
(x right, y down, z forward); pixels are (u right, v down).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SOURCES = ("camera", "hands", "slam")
from labelbot.wire.types import POINT_NAMES  # noqa: E402,F401 (the one home of the names)


def _array(obj: object, name: str, shape: tuple[int | None, ...], allow_none: bool = False) -> None:
    """Validate and freeze an array field of a frozen dataclass."""
    value = getattr(obj, name)
    if value is None:
        if allow_none:
            return
        raise ValueError(f"{type(obj).__name__}.{name} must not be None")
    arr = np.array(value, dtype=np.float64)
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        raise ValueError(f"{type(obj).__name__}.{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{type(obj).__name__}.{name} contains NaN or infinite values")
    arr.setflags(write=False)
    object.__setattr__(obj, name, arr)


# ----------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class HandInput:
    """One hand of the person: ``landmarks`` (21, 2) px, MediaPipe order; ``score`` the
    tracker's confidence; ``fingertip_px`` (2,) the index tip; ``fingertip_m`` (3,) the
    service's 3D index tip in the camera frame, or None when depth had no reading (the service
    reads it for the right hand only: the left hand confirms, it never points)."""

    landmarks: np.ndarray
    score: float = 1.0
    fingertip_px: np.ndarray | None = None
    fingertip_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        _array(self, "landmarks", (21, 2))
        if self.fingertip_px is None:
            object.__setattr__(self, "fingertip_px", self.landmarks[8])
        _array(self, "fingertip_px", (2,))
        _array(self, "fingertip_m", (3,), allow_none=True)


@dataclass(frozen=True)
class HandsSeen:
    """The person's hands in one color frame (``right``/``left`` = anatomical side)."""

    stamp_s: float
    right: HandInput | None = None
    left: HandInput | None = None


@dataclass(frozen=True)
class Heard:
    """Recognised speech; partial results have ``is_final=False``."""

    stamp_s: float
    text: str
    is_final: bool = True


@dataclass(frozen=True)
class PointMeasured:
    """The service's answer to MeasurePoint: the robust point (3,) m in the camera frame,
    or ``point_m=None`` with a ``reason`` when the samples were rejected."""

    stamp_s: float
    name: str
    point_m: np.ndarray | None
    spread_m: float = 0.0
    n_inliers: int = 0
    reason: str | None = None

    def __post_init__(self) -> None:
        _array(self, "point_m", (3,), allow_none=True)


@dataclass(frozen=True)
class BoxChecked:
    """The service's answer to CheckBox: the 3-degree check of P1→P2 against Aux1→Aux2."""

    stamp_s: float
    accepted: bool
    angle_p1p2_deg: float = 0.0
    angle_aux_deg: float = 0.0
    reason: str | None = None


@dataclass(frozen=True)
class Halted:
    """The base stopped at scan stop ``stop_index`` (0-based)."""

    stamp_s: float
    stop_index: int


@dataclass(frozen=True)
class ViewSaved:
    stamp_s: float
    view_id: str


@dataclass(frozen=True)
class SaveFailed:
    stamp_s: float
    reason: str


@dataclass(frozen=True)
class ScanFinished:
    """The base has visited every stop (or cannot go on); ``note`` says why the scan ended short (no safe stop,
    goals the base refused, faces no stop sees), for the person to hear."""

    stamp_s: float
    note: str | None = None


@dataclass(frozen=True)
class InputStale:
    """An input stream stopped (``source`` in SOURCES)."""

    stamp_s: float
    source: str

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {self.source!r}")


@dataclass(frozen=True)
class InputFresh:
    """An input stream that was stale delivers again."""

    stamp_s: float
    source: str

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {self.source!r}")


@dataclass(frozen=True)
class Tick:
    """Time passes (drives timeouts when nothing else arrives)."""

    stamp_s: float


@dataclass(frozen=True)
class RemoteAbort:
    stamp_s: float
    reason: str = "remote abort"


@dataclass(frozen=True)
class RemoteCancel:
    stamp_s: float


@dataclass(frozen=True)
class RemoteScan:
    """Start the scan: of the checked box in ``ready``; in ``idle`` of the known objects ``objects``
    (their ids; all of them for none), with no object taught."""

    stamp_s: float
    objects: tuple[str, ...] = ()


@dataclass(frozen=True)
class RemoteResume:
    """Scan the stops an interrupted session still lacks (the service knows its object)."""

    stamp_s: float


@dataclass(frozen=True)
class RemoteLabel:
    """A typed label in the spoken grammar ("start mug space kim end") or just the name."""

    stamp_s: float
    text: str


@dataclass(frozen=True)
class ProposalMade:
    """The service's answer to ProposeBox: a box proposed for the touched object (``ok``; its size
    ``dimensions_m`` (3,) and ``confidence`` for the prompt), or none with the ``reason`` (said)."""

    stamp_s: float
    ok: bool
    reason: str | None = None
    dimensions_m: tuple[float, float, float] | None = None
    confidence: float = 0.0


Event = (HandsSeen | Heard | PointMeasured | BoxChecked | Halted | ViewSaved | SaveFailed
         | ScanFinished | InputStale | InputFresh | Tick | RemoteAbort | RemoteCancel | RemoteScan
         | RemoteLabel | RemoteResume | ProposalMade)
EVENT_TYPES = Event.__args__


# ---------------------------------------------------------------------------- outputs
@dataclass(frozen=True)
class Prompt:
    """What to show and say on entering ``state`` (or on a re-prompt)."""

    state: str
    text: str


@dataclass(frozen=True)
class Countdown:
    """A confirmation hold in progress: ``command`` fires in ``remaining_s``."""

    command: str
    remaining_s: float
    progress: float


@dataclass(frozen=True)
class MeasurePoint:
    """Ask the service for the robust 3D point ``name`` from ``samples_m`` (N, 3), the index
    fingertips in the camera frame gathered during the confirmation hold."""

    name: str
    samples_m: np.ndarray

    def __post_init__(self) -> None:
        _array(self, "samples_m", (None, 3))


@dataclass(frozen=True)
class ForgetPoint:
    name: str


@dataclass(frozen=True)
class CheckBox:
    """Ask the service to fit the box and run the 3-degree check; ``points`` name -> (3,) m."""

    points: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class BeginScan:
    pass


@dataclass(frozen=True)
class BeginKnownScan:
    """Scan the known objects ``objects`` (ids; all for none): the service plans stops around them,
    drives them and labels every known object it sees, in a new session that teaches no object."""

    objects: tuple[str, ...] = ()


@dataclass(frozen=True)
class StopBase:
    pass


@dataclass(frozen=True)
class SaveView:
    stop_index: int


@dataclass(frozen=True)
class LabelSet:
    name: str
    owner: str | None = None
    place: str | None = None


@dataclass(frozen=True)
class SessionFinished:
    """The scan is over; ``views`` are the saved view ids in order."""

    views: tuple[str, ...] = ()


@dataclass(frozen=True)
class Aborted:
    reason: str


@dataclass(frozen=True)
class ProposeBox:
    """Ask the service to propose the box of the object under the touched point ``point_m`` (3,) m,
    camera frame (from the frames of the touch, once the hand has left it)."""

    point_m: np.ndarray

    def __post_init__(self) -> None:
        _array(self, "point_m", (3,))


@dataclass(frozen=True)
class AcceptObject:
    """The object's box joins the session's table: its proposal, accepted by a thumb up, or (the corners'
    fallback in touch mode) the box of its six points, just checked."""


@dataclass(frozen=True)
class RejectProposal:
    """The person said no (fist), or there was no proposal: the object is taught by its six corners."""


@dataclass(frozen=True)
class NextObject:
    """Another object of the same table is taught: the label that follows is a new object's."""


@dataclass(frozen=True)
class UndoObject:
    """The object accepted last is not on the table any more (the person took it back before the scan)."""


Action = (Prompt | Countdown | MeasurePoint | ForgetPoint | CheckBox | BeginScan | BeginKnownScan | StopBase
          | SaveView | LabelSet | SessionFinished | Aborted | ProposeBox | AcceptObject | RejectProposal
          | NextObject | UndoObject)
