"""Report figures: one PNG per view, drawn from the metrics' series; the core imports without
matplotlib."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from foot_contact_physics.core.character import build_character
from foot_contact_physics.core.metrics import motion_series, tracking_series
from foot_contact_physics.core.procedural_walk import SOLE, procedural_walk
from foot_contact_physics.core.reference import build_reference
from foot_contact_physics.core.report_plots import write_report_plots
from foot_contact_physics.core.rig import detect_rig

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def walk():
    motion = procedural_walk(seconds=2.0)
    character = build_character(
        motion, detect_rig(motion.skeleton), settings={"foot": {"sole_below_ball": SOLE}}
    )
    reference = build_reference(character, motion)
    return character, reference.q, reference.fps


def test_writes_one_readable_png_per_view(walk, tmp_path):
    image = pytest.importorskip("matplotlib.image")
    character, q, fps = walk
    after = q.copy()
    after[:, 2] += 0.01
    before_series = motion_series(character, q, fps)
    forces = np.zeros((len(q), 4, 3))
    forces[..., 2] = before_series.body_weight / 4
    after_series = motion_series(character, after, fps, contact_forces=forces)
    paths = write_report_plots(
        tmp_path / "report", before_series, after_series, tracking_series(character, q, after), title="walk"
    )
    assert [p.name for p in paths] == ["feet.png", "vertical_force.png", "zmp.png", "tracking.png"]
    for path in paths:
        assert path.read_bytes()[:8] == PNG
        pixels = image.imread(path)
        assert pixels.shape[0] > 300 and pixels.shape[1] > 600
        assert pixels[..., :3].std() > 0.05, f"{path.name} is blank"


def test_without_an_after_or_tracking_only_the_before_views(walk, tmp_path):
    pytest.importorskip("matplotlib")
    character, q, fps = walk
    paths = write_report_plots(tmp_path, motion_series(character, q, fps))
    assert [p.name for p in paths] == ["feet.png", "vertical_force.png", "zmp.png"]


def test_vertical_force_comes_from_contact_forces_when_given(walk):
    character, q, fps = walk
    forces = np.zeros((len(q), 3, 3))
    forces[:, :, 2] = np.arange(len(q))[:, None]
    series = motion_series(character, q, fps, contact_forces=forces)
    assert np.allclose(series.vertical_force, 3 * np.arange(len(q)))
    assert series.force_source == "contact forces"
    with pytest.raises(ValueError, match="contact forces"):
        motion_series(character, q, fps, contact_forces=forces[:-1])


def test_core_imports_without_matplotlib():
    code = (
        "import sys; sys.modules['matplotlib'] = None\n"
        "import foot_contact_physics.core.metrics, foot_contact_physics.core.report_plots as r\n"
        "try:\n    r.write_report_plots('/nonexistent', None)\nexcept ImportError:\n    print('lazy')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "lazy"
