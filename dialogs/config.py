"""Dialog settings. Construct freely; ``validate()`` (called by ``from_dict`` and ``Dialog``)
raises a ValueError naming the bad key. Durations are seconds of data time."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields


@dataclass
class DialogConfig:
    hold_s: float = 1.0              # confirmation hold before a command fires
    min_score: float = 0.3           # gesture margin needed on both hands (real photos: 0.23-0.55 under noise)
    gate_max_gap_s: float = 0.5      # no hand frame for this long = hands lost (hold resets)
    label_timeout_s: float = 8.0     # no speech for this long after 'start' -> incomplete
    name_timeout_s: float = 60.0     # waiting for the spoken label
    point_timeout_s: float = 90.0    # waiting in each point state P0..Aux2
    validate_timeout_s: float = 10.0  # waiting for BoxChecked
    ready_timeout_s: float = 120.0   # waiting for the start-scanning command
    clash_timeout_s: float = 60.0    # waiting for keep-both / replace when the spoken name is known
    scan_timeout_s: float = 120.0    # waiting for the next halt while the base moves
    save_timeout_s: float = 15.0     # waiting for ViewSaved / SaveFailed
    paused_timeout_s: float = 60.0   # waiting for stale inputs to come back
    max_reprompts: int = 1           # re-prompts after a timeout before aborting to idle
    rejected_s: float = 3.0          # how long "the points disagree" shows before P0
    done_s: float = 3.0              # how long "done" shows before idle
    stops: int = 8                   # views to save before the session is finished
    sample_count: int = 20           # fingertip samples kept per point (the latest ones)
    min_samples: int = 5             # fewer fingertip samples with depth -> re-prompt

    def validate(self) -> "DialogConfig":
        for f in fields(self):
            value = getattr(self, f.name)
            kind = int if f.type in ("int", int) else float
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"dialog config '{f.name}' must be a number, got {value!r}")
            if kind is int and int(value) != value:
                raise ValueError(f"dialog config '{f.name}' must be a whole number, got {value!r}")
            if f.name == "min_score":
                if not 0.0 <= value <= 1.0:
                    raise ValueError(f"dialog config 'min_score' must be within 0..1, got {value}")
            elif f.name == "max_reprompts":
                if value < 0:
                    raise ValueError(f"dialog config 'max_reprompts' must be >= 0, got {value}")
            elif not value > 0:
                raise ValueError(f"dialog config '{f.name}' must be > 0, got {value}")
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
