"""Anthropometric segment tables (de Leva 1996) and the rigid-body inertia of one segment.

A table row gives a segment's mass as a fraction of body mass, its centre of mass as a fraction of
the distance between two landmarks, and its three radii of gyration as fractions of that distance.
`segment_inertia` turns a row into a mass, a centre of mass and an inertia tensor for a segment
whose landmarks are placed in space (metres, any frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .presets import PRESETS_DIR, Field, PresetError, load_preset

DE_LEVA_1996 = PRESETS_DIR / "anthropometry" / "de_leva_1996.toml"

SEGMENTS = (
    "head",
    "upper_trunk",
    "middle_trunk",
    "lower_trunk",
    "upper_arm",
    "forearm",
    "hand",
    "thigh",
    "shank",
    "foot",
)
"""Rows every table has; the four trunk-and-head rows once, the limb rows once per side."""
PAIRED = ("upper_arm", "forearm", "hand", "thigh", "shank", "foot")

_ROW = {
    "origin": Field(str),
    "end": Field(str),
    "length": Field(float, low=0.0),
    "mass": Field(float, low=0.0, high=100.0),
    "com": Field(float, low=0.0, high=100.0),
    "r_sagittal": Field(float, low=0.0, high=100.0),
    "r_transverse": Field(float, low=0.0, high=100.0),
    "r_longitudinal": Field(float, low=0.0, high=100.0),
}
_SEX = {
    "stature": Field(float, low=0.5, high=2.5),
    "mass": Field(float, low=10.0),
    **{s: _ROW for s in SEGMENTS},
}
SCHEMA = {"source": Field(str), "male": _SEX, "female": _SEX}


@dataclass(frozen=True)
class SegmentRow:
    """One segment of a table; fractions are plain ratios (not percent)."""

    origin: str  # landmark the centre of mass is measured from
    end: str
    length: float  # [m] in the table's sample
    mass_fraction: float  # of body mass
    com_fraction: float  # of the origin-to-end distance, from `origin`
    gyration: tuple[float, float, float]  # (sagittal, transverse, longitudinal) radii / length


@dataclass(frozen=True)
class Anthropometry:
    """A table for one sex: the sample's stature [m] and body mass [kg], and its segment rows."""

    source: str
    sex: str
    stature: float
    body_mass: float
    rows: dict[str, SegmentRow]

    def mass_fractions(self) -> dict[str, float]:
        """Fraction of body mass per body part, paired segments split into left_ and right_."""
        out = {}
        for name, row in self.rows.items():
            if name in PAIRED:
                out[f"left_{name}"] = out[f"right_{name}"] = row.mass_fraction
            else:
                out[name] = row.mass_fraction
        return out


def load_anthropometry(sex: str = "male", path: str | Path = DE_LEVA_1996) -> Anthropometry:
    """The table for `sex` ("male" or "female") from a TOML file with the de Leva layout."""
    data = load_preset(path, SCHEMA)
    if sex not in ("male", "female"):
        raise PresetError(f"{path}: sex must be 'male' or 'female', got {sex!r}")
    table = data[sex]
    rows = {
        name: SegmentRow(
            origin=r["origin"],
            end=r["end"],
            length=r["length"],
            mass_fraction=r["mass"] / 100.0,
            com_fraction=r["com"] / 100.0,
            gyration=(r["r_sagittal"] / 100.0, r["r_transverse"] / 100.0, r["r_longitudinal"] / 100.0),
        )
        for name, r in ((s, table[s]) for s in SEGMENTS)
    }
    return Anthropometry(data["source"], sex, table["stature"], table["mass"], rows)


def segment_inertia(
    row: SegmentRow, mass: float, origin: np.ndarray, end: np.ndarray, sagittal: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass (3,) [m] and inertia about it (3, 3) [kg m^2] of a segment of `mass` [kg].

    `origin`, `end` are the row's landmarks [m]; `sagittal` is the direction of the sagittal
    (antero-posterior) axis, made orthogonal to the long axis here; all three in one frame, in which
    the results are expressed. Radii scale with the actual origin-to-end distance.
    """
    origin, end = np.asarray(origin, dtype=float), np.asarray(end, dtype=float)
    axis = end - origin
    length = float(np.linalg.norm(axis))
    if length <= 0.0:
        raise ValueError(f"segment from {row.origin} to {row.end} has zero length")
    long_axis = axis / length
    sag = np.asarray(sagittal, dtype=float) - long_axis * (long_axis @ sagittal)
    if np.linalg.norm(sag) < 1e-9:
        raise ValueError(f"sagittal axis of segment {row.origin}-{row.end} is along its long axis")
    sag /= np.linalg.norm(sag)
    trans = np.cross(long_axis, sag)
    frame = np.column_stack([sag, trans, long_axis])
    moments = mass * (np.asarray(row.gyration) * length) ** 2
    return origin + row.com_fraction * axis, frame @ np.diag(moments) @ frame.T
