"""The de Leva (1996) table as loaded, and the inertia of one segment built from a row."""

from __future__ import annotations

import numpy as np
import pytest

from foot_contact_physics.core.anthropometry import DE_LEVA_1996, load_anthropometry, segment_inertia
from foot_contact_physics.core.presets import PresetError


@pytest.mark.parametrize("sex", ["male", "female"])
def test_mass_fractions_sum_to_one(sex):
    """Sixteen published percentages with two decimals: their sum is 100 up to their rounding."""
    fractions = load_anthropometry(sex).mass_fractions()
    assert len(fractions) == 16
    assert abs(sum(fractions.values()) - 1.0) <= 16 * 0.00005


@pytest.mark.parametrize("sex", ["male", "female"])
def test_trunk_rows_tile_the_published_trunk(sex):
    """Upper, middle and lower trunk (C7 to mid-hip) add up to de Leva's whole trunk: 43.46 % and
    60.33 cm for men, 42.57 % and 61.48 cm for women."""
    rows = load_anthropometry(sex).rows
    parts = [rows[r] for r in ("upper_trunk", "middle_trunk", "lower_trunk")]
    mass, length = {"male": (0.4346, 0.6033), "female": (0.4257, 0.6148)}[sex]
    assert sum(p.mass_fraction for p in parts) == pytest.approx(mass, abs=1e-6)
    assert sum(p.length for p in parts) == pytest.approx(length, abs=1e-6)
    assert [(p.origin, p.end) for p in parts] == [("CERV", "XYPH"), ("XYPH", "OMPH"), ("OMPH", "MIDH")]


def test_segment_inertia_has_the_table_radii():
    row = load_anthropometry("male").rows["thigh"]
    origin, end = np.array([0.1, 0.0, 0.9]), np.array([0.1, 0.05, 0.5])
    com, inertia = segment_inertia(row, 10.0, origin, end, sagittal=np.array([0.0, -1.0, 0.0]))
    length = np.linalg.norm(end - origin)
    assert com == pytest.approx(origin + row.com_fraction * (end - origin))
    axis = (end - origin) / length
    assert axis @ inertia @ axis == pytest.approx(10.0 * (row.gyration[2] * length) ** 2)
    moments = np.sort(np.linalg.eigvalsh(inertia))
    expected = np.sort(10.0 * (np.array(row.gyration) * length) ** 2)
    assert moments == pytest.approx(expected)


@pytest.mark.parametrize("sex", ["male", "female"])
def test_every_row_is_a_possible_rigid_body(sex):
    """Principal moments of any rigid body obey the triangle inequality (I1 + I2 >= I3)."""
    for name, row in load_anthropometry(sex).rows.items():
        moments = np.sort(np.square(row.gyration))
        assert moments[0] + moments[1] >= moments[2], name


def test_a_wrong_key_is_named(tmp_path):
    bad = tmp_path / "table.toml"
    bad.write_text(DE_LEVA_1996.read_text().replace("r_sagittal = 30.3", "r_sagital = 30.3", 1))
    with pytest.raises(PresetError, match=r"male\.head\.r_sagital"):
        load_anthropometry("male", bad)
