"""`footcontact inspect` on every shared clip: the character, its feet, the frame-rate check, ghost force."""

import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
from conftest import MOCAP_DIR

from foot_contact_physics.addon.cli import main
from foot_contact_physics.addon.inspect_command import inspect_file
from foot_contact_physics.core.ghost_force import G

CLIPS = sorted(p.name for p in MOCAP_DIR.glob("*.bvh"))


@pytest.fixture(scope="module", params=CLIPS or ["(no clip)"])
def inspected(request):
    if not MOCAP_DIR.is_dir():
        pytest.skip(f"mocap clips not found at {MOCAP_DIR}")
    return request.param, inspect_file(MOCAP_DIR / request.param, mass=72.5)


def test_character_and_feet(inspected):
    _, ins = inspected
    report = ins.report()
    assert 40 <= report["dof"] <= 50
    assert sum(report["segment_masses_kg"].values()) == pytest.approx(72.5, abs=1e-9)
    for side in ("left", "right"):
        foot = report["feet"][side]
        assert foot["points"] >= 9 and 0.12 < foot["length_m"] < 0.35
        assert 0.0 < foot["down_fraction"] <= 1.0


def test_true_rate_gives_no_frame_rate_warning(inspected):
    name, ins = inspected
    assert ins.stats.frame_rate_warning is None, name


def test_ghost_force_is_a_fraction_of_body_weight(inspected):
    _, ins = inspected
    ghost = ins.ghost.percent
    assert ghost.shape == (ins.reference.n_frames,)
    assert np.all(np.isfinite(ghost)) and np.all(ghost >= 0)
    summary = ins.ghost.summary()
    assert summary["median_pct"] <= summary["p95_pct"] <= summary["max_pct"]
    # With no foot down nothing can push: the ghost is the whole external force m (a_com + g).
    model, ref = ins.character.model, ins.reference
    data = model.createData()
    for f in np.flatnonzero(ins.schedule.flight):
        pin.centerOfMass(model, data, ref.q[f], ref.v[f], ref.a[f])
        needed = ins.character.total_mass * np.linalg.norm(data.acom[0] + [0.0, 0.0, G])
        assert ins.ghost.force[f] == pytest.approx(needed, rel=1e-6)
    # Mocap is close to physical most of the time: the median frame is supplied by the ground.
    assert summary["median_pct"] < 10.0


@pytest.mark.parametrize("clip", [c for c in CLIPS if c.startswith("bandai")] or ["(no clip)"])
def test_bandai_read_at_120_fps_is_warned(clip, capsys):
    if not MOCAP_DIR.is_dir():
        pytest.skip(f"mocap clips not found at {MOCAP_DIR}")
    assert main(["inspect", "--fps", "120", "--json", str(MOCAP_DIR / clip)]) == 0
    out = capsys.readouterr().out
    report = json.loads(out[out.index("{") :])
    warning = report[str(MOCAP_DIR / clip)]["clip"]["frame_rate_warning"]
    assert warning is not None and "frame rate may be wrong" in warning


def test_a_file_that_is_not_a_character_is_reported_not_raised(tmp_path):
    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    # a real process: what Blender's importer prints reaches the user's terminal at the fd level
    run = subprocess.run(
        [sys.executable, "-m", "foot_contact_physics.addon.cli", "inspect", str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 1
    assert "broken.bvh: cannot inspect:" in run.stdout
    assert "Traceback" not in run.stdout + run.stderr
