"""Clip statistics and the frame-rate plausibility check.

Inputs are world positions in metres, z up; speeds in m/s, accelerations in m/s^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .presets import PRESETS_DIR, Field, load_preset

FRAME_RATE_SCHEMA = {
    "root_speed_p95_max": Field(float, low=0.0),
    "foot_speed_p99_max": Field(float, low=0.0),
    "root_vertical_accel_p95_max": Field(float, low=0.0),
    "common_rates": Field(list, item=float),
}


@dataclass
class ClipStats:
    frames: int
    fps: float
    duration_s: float
    root_speed: dict[str, float]  # horizontal, m/s: p50, p95, max
    foot_speed: dict[str, float]  # any foot point, m/s: p50, p95, p99
    root_vertical_accel_p95: float  # m/s^2
    frame_rate_warning: str | None

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def frame_rate_limits() -> dict:
    """The plausibility limits of `presets/checks/frame_rate.toml`."""
    return load_preset(PRESETS_DIR / "checks" / "frame_rate.toml", FRAME_RATE_SCHEMA)


def clip_stats(
    root: np.ndarray, foot_points: np.ndarray, fps: float, limits: dict | None = None
) -> ClipStats:
    """Statistics of a clip from its root track (F, 3) and foot points (F, P, 3) at `fps`."""
    limits = limits or frame_rate_limits()
    frames = root.shape[0]
    measures = _measures(root, foot_points, fps)
    warning = None
    if frames >= 4 and _implausible(measures, limits):
        plausible = [
            r
            for r in limits["common_rates"]
            if r < fps and not _implausible(_measures(root, foot_points, r), limits)
        ]
        offer = f"; try --fps {plausible[-1]:g} or lower" if plausible else ""
        warning = (
            f"motion too fast to be human at {fps:g} fps (root {measures['root_p95']:.1f} m/s, "
            f"feet {measures['foot_p99']:.1f} m/s, vertical acceleration {measures['vacc_p95']:.0f} m/s^2): "
            f"the file's frame rate may be wrong{offer}"
        )
    speed = _speeds(root[:, None, :2], fps)[:, 0] if frames > 1 else np.zeros(1)
    feet = _speeds(foot_points, fps).ravel() if frames > 1 else np.zeros(1)
    return ClipStats(
        frames=frames,
        fps=fps,
        duration_s=(frames - 1) / fps,
        root_speed={k: float(np.percentile(speed, p)) for k, p in (("p50", 50), ("p95", 95), ("max", 100))},
        foot_speed={k: float(np.percentile(feet, p)) for k, p in (("p50", 50), ("p95", 95), ("p99", 99))},
        root_vertical_accel_p95=measures["vacc_p95"],
        frame_rate_warning=warning,
    )


def _speeds(points: np.ndarray, fps: float) -> np.ndarray:
    """(F-1, P) speeds of points (F, P, D) [m/s]."""
    return np.linalg.norm(np.diff(points, axis=0), axis=-1) * fps


def _measures(root: np.ndarray, foot_points: np.ndarray, fps: float) -> dict[str, float]:
    if root.shape[0] < 3:
        return {"root_p95": 0.0, "foot_p99": 0.0, "vacc_p95": 0.0}
    return {
        "root_p95": float(np.percentile(_speeds(root[:, None, :2], fps), 95)),
        "foot_p99": float(np.percentile(_speeds(foot_points, fps), 99)),
        "vacc_p95": float(np.percentile(np.abs(np.diff(root[:, 2], 2)) * fps * fps, 95)),
    }


def _implausible(measures: dict[str, float], limits: dict) -> bool:
    return (
        measures["root_p95"] > limits["root_speed_p95_max"]
        or measures["foot_p99"] > limits["foot_speed_p99_max"]
        or measures["vacc_p95"] > limits["root_vertical_accel_p95_max"]
    )
