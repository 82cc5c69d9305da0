"""When each foot point of the reference touches the ground: a frames x points schedule.

Input: world positions of foot points over the frames (F, P, 3) [m, z up], the frame rate and the
ground height. A point goes down when it is lower than `height_on` above the ground and slower than
`speed_on`, and comes up when it is higher than `height_off` or faster than `speed_off` (hysteresis:
the "off" thresholds are looser). Gaps shorter than `min_gap_frames` between two contacts are then
filled and contacts shorter than `min_contact_frames` removed. The result is plain data: the UI may
show and edit `active`; the simulation only reads it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .presets import Field, PresetError, load_preset, preset_path

SCHEDULE_SCHEMA = {
    "height": {"on": Field(float, low=0.0, high=1.0), "off": Field(float, low=0.0, high=1.0)},
    "speed": {"on": Field(float, low=0.0, high=100.0), "off": Field(float, low=0.0, high=100.0)},
    "span": {
        "min_contact_frames": Field(int, low=1, high=1000),
        "min_gap_frames": Field(int, low=0, high=1000),
    },
}


@dataclass(frozen=True)
class ScheduleThresholds:
    """Heights [m] above the ground, speeds [m/s], spans [frames]."""

    height_on: float
    height_off: float
    speed_on: float
    speed_off: float
    min_contact_frames: int
    min_gap_frames: int


def load_thresholds(name_or_path: str | Path = "default") -> ScheduleThresholds:
    """Load presets/contacts/<name>.toml (or a TOML path); the "off" thresholds must be looser."""
    path = preset_path("contacts", name_or_path)
    d = load_preset(path, SCHEDULE_SCHEMA, "contacts")
    h, s, span = d["height"], d["speed"], d["span"]
    if h["off"] < h["on"] or s["off"] < s["on"]:
        raise PresetError(f"{path}: 'off' thresholds must be at least the 'on' ones (hysteresis)")
    return ScheduleThresholds(
        h["on"], h["off"], s["on"], s["off"], span["min_contact_frames"], span["min_gap_frames"]
    )


@dataclass
class FootSummary:
    """One foot: frames with any of its points down, and the contact spans [start, end) in frames."""

    foot: str
    active: np.ndarray  # (F,) bool
    spans: list[tuple[int, int]]


@dataclass
class ContactSchedule:
    """`active[f, p]`: point p is on the ground at frame f. Edit `active`; summaries follow it."""

    active: np.ndarray  # (F, P) bool
    point_names: list[str]
    point_feet: list[str]
    fps: float

    def foot(self, foot: str) -> FootSummary:
        cols = [i for i, f in enumerate(self.point_feet) if f == foot]
        if not cols:
            raise KeyError(f"no points on foot {foot!r}")
        down = self.active[:, cols].any(axis=1)
        return FootSummary(foot, down, spans(down))

    def feet(self) -> list[FootSummary]:
        return [self.foot(f) for f in dict.fromkeys(self.point_feet)]

    @property
    def flight(self) -> np.ndarray:
        """(F,) bool: frames where no point is down."""
        return ~self.active.any(axis=1)

    def flight_spans(self) -> list[tuple[int, int]]:
        return spans(self.flight)


def detect_contacts(
    positions: np.ndarray,
    fps: float,
    point_names: list[str],
    point_feet: list[str],
    ground: float = 0.0,
    thresholds: ScheduleThresholds | None = None,
) -> ContactSchedule:
    """The contact schedule of reference point positions (F, P, 3) [m] sampled at `fps` [1/s].

    `thresholds` default to presets/contacts/default.toml.
    """
    th = thresholds or load_thresholds()
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise ValueError(f"positions must be (frames, points, 3), got {positions.shape}")
    if positions.shape[1] != len(point_names) or len(point_names) != len(point_feet):
        raise ValueError("one name and one foot per point")
    height = positions[..., 2] - ground
    if len(positions) > 1:
        speed = np.linalg.norm(np.gradient(positions, axis=0), axis=2) * fps
    else:
        speed = np.zeros(height.shape)
    down = _hysteresis(height, speed, th)
    for p in range(down.shape[1]):
        down[:, p] = _clean_spans(down[:, p], th.min_contact_frames, th.min_gap_frames)
    return ContactSchedule(down, list(point_names), list(point_feet), float(fps))


def _hysteresis(height: np.ndarray, speed: np.ndarray, th: ScheduleThresholds) -> np.ndarray:
    goes_down = (height < th.height_on) & (speed < th.speed_on)
    goes_up = (height > th.height_off) | (speed > th.speed_off)
    down = np.zeros(height.shape, dtype=bool)
    state = goes_down[0].copy()
    for f in range(len(height)):
        state = np.where(state, ~goes_up[f], goes_down[f])
        down[f] = state
    return down


def _clean_spans(down: np.ndarray, min_contact: int, min_gap: int) -> np.ndarray:
    """Fill inner gaps shorter than `min_gap`, then drop contacts shorter than `min_contact`."""
    out = down.copy()
    for start, end in spans(~out):
        if start > 0 and end < len(out) and end - start < min_gap:
            out[start:end] = True
    for start, end in spans(out):
        if end - start < min_contact:
            out[start:end] = False
    return out


def frame_runs(frames) -> list[tuple[int, int]]:
    """Runs of consecutive frame numbers in `frames` (any order), as inclusive (first, last) pairs."""
    f = np.unique(np.asarray(list(frames), dtype=int))
    if not len(f):
        return []
    breaks = np.flatnonzero(np.diff(f) > 1)
    return list(zip(np.r_[f[0], f[breaks + 1]].tolist(), np.r_[f[breaks], f[-1]].tolist(), strict=True))


def spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """Runs of True in a (F,) bool array as [start, end) frame pairs."""
    edges = np.diff(np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True))
