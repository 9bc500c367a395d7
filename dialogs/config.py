"""Dialog settings. Construct freely; ``validate()`` (called by ``from_dict`` and ``Dialog``)
raises a ValueError naming the bad key. Durations are seconds of data time."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from labelbot.wire.setting import check_number, declared, setting


@dataclass(frozen=True)
class DialogConfig:
    """The dialog's timing and thresholds (the configuration's ``[dialog]`` section)."""

    teach: str = setting("touch", "how an object is taught: 'touch' (the robot proposes the box from one touch, "
                         "the person confirms; the six corners when it cannot or the person says no) or "
                         "'corners' (the paper's six points)", choices=("touch", "corners"))
    hold_s: float = setting(1.0, "confirmation hold before a command fires", low=0.0, low_open=True, high=10.0)
    min_score: float = setting(0.3, "gesture margin needed on both hands (real photos: 0.23-0.55 under noise)",
                               low=0.0, high=1.0)
    gate_max_gap_s: float = setting(0.5, "no hand frame for this long = hands lost (the hold resets)", low=0.0,
                                    low_open=True, high=10.0)
    label_timeout_s: float = setting(8.0, "no speech for this long after 'start' -> incomplete", low=0.0,
                                     low_open=True, high=600.0)
    name_timeout_s: float = setting(60.0, "waiting for the spoken label", low=0.0, low_open=True, high=3600.0)
    point_timeout_s: float = setting(90.0, "waiting in each point state P0..Aux2", low=0.0, low_open=True,
                                     high=3600.0)
    validate_timeout_s: float = setting(10.0, "waiting for the box check", low=0.0, low_open=True, high=600.0)
    ready_timeout_s: float = setting(120.0, "waiting for the start-scanning command", low=0.0, low_open=True,
                                     high=3600.0)
    propose_timeout_s: float = setting(10.0, "waiting for the robot's proposal after the touch", low=0.0,
                                       low_open=True, high=600.0)
    proposal_timeout_s: float = setting(60.0, "waiting for thumb up (it is the object) or fist (show the corners)",
                                        low=0.0, low_open=True, high=3600.0)
    clash_timeout_s: float = setting(60.0, "waiting for keep-both / replace when the spoken name is known", low=0.0,
                                     low_open=True, high=3600.0)
    scan_timeout_s: float = setting(120.0, "waiting for the next halt while the base moves", low=0.0, low_open=True,
                                    high=3600.0)
    save_timeout_s: float = setting(15.0, "waiting for a view to be saved (or its failure)", low=0.0, low_open=True,
                                    high=600.0)
    paused_timeout_s: float = setting(60.0, "waiting for stale inputs to come back", low=0.0, low_open=True,
                                      high=3600.0)
    max_reprompts: int = setting(1, "re-prompts after a timeout before aborting to idle", low=0, high=10)
    max_rejections: int = setting(5, "rounds of six points the 3 degree check may reject for one object; then the "
                                  "robot says why it gives up on it and saves nothing for it", low=1, high=100)
    give_up_s: float = setting(5.0, "how long \"I give up on the object\" shows before the table or idle", low=0.0,
                               low_open=True, high=60.0)
    rejected_s: float = setting(3.0, "how long \"the points disagree\" shows before P0", low=0.0, low_open=True,
                                high=60.0)
    done_s: float = setting(3.0, "how long \"done\" shows before idle", low=0.0, low_open=True, high=60.0)
    stops: int | None = setting(None, "views to save before the session is finished; unset = one per scan stop "
                                "(the scan plan's stops and the labeling spot)", low=1, high=1000, example="9")
    sample_count: int = setting(20, "fingertip samples kept per point (the latest ones)", low=1, high=1000)
    min_samples: int = setting(5, "fewer fingertip samples with depth -> re-prompt", low=1, high=1000)

    def validate(self) -> "DialogConfig":
        for f, declared_as in declared(type(self)):
            value = getattr(self, f.name)
            if value is None and f.name == "stops":
                continue
            if declared_as.choices is not None:
                if value not in declared_as.choices:
                    raise ValueError(f"dialog config '{f.name}' must be one of "
                                     f"{', '.join(map(repr, declared_as.choices))}, got {value!r}")
                continue
            check_number(f"dialog config '{f.name}'", value, declared_as, integer=f.type in ("int", "int | None"))
        if self.min_samples > self.sample_count:
            raise ValueError(f"dialog config 'min_samples' ({self.min_samples}) must not exceed "
                             f"'sample_count' ({self.sample_count})")
        return self

    @classmethod
    def from_dict(cls, d: dict) -> "DialogConfig":
        """Build from a mapping (e.g. a TOML table); unknown keys are errors."""
        if not isinstance(d, dict):
            raise ValueError(f"dialog config must be a table/dict, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        for key in d:
            if key not in known:
                raise ValueError(f"unknown dialog config key '{key}'; known keys: {sorted(known)}")
        return cls(**d).validate()

    def to_dict(self) -> dict:
        return asdict(self)
