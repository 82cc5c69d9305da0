"""A clip cleans the same whatever BLAS kernels numpy picks for the CPU it runs on, and wherever
its arrays sit in memory.

numpy's OpenBLAS chooses its kernels by CPU at run time, so two machines round differently. The
simulation must not turn that round-off into a different motion: the kick used to re-sync 7 times
with AVX-512 kernels and 11 with AVX2 ones (a foot's weight switched at exactly zero height error,
where every re-sync starts; docs/findings.md, "The same result on every machine"). And numpy's
arctan2 took another loop, rounding differently, for a strided input that the allocator happened
to place its output behind (core/stable_math.py)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import numpy as np
import pytest

from foot_contact_physics.core.pipeline import Cleaner, CleanSettings
from foot_contact_physics.core.procedural_walk import procedural_walk
from foot_contact_physics.core.reference import bone_frames, project_configurations

# cleans the clip argv[1] (Case 1, default presets) and saves the simulated configurations to argv[2]
CLEAN = """
import sys
from pathlib import Path
import numpy as np
from foot_contact_physics.addon.action_io import read_motion
from foot_contact_physics.addon.scene_import import load_armature
from foot_contact_physics.core.pipeline import Cleaner, CleanSettings
cleaner = Cleaner(read_motion(load_armature(Path(sys.argv[1]))), CleanSettings(case="case1"))
while not cleaner.done:
    cleaner.advance(50)
np.save(sys.argv[2], cleaner.result().simulation.q)
"""


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86-64 OpenBLAS kernels")
def test_the_kick_cleans_the_same_with_two_blas_kernels(mocap_dir, tmp_path):
    """The kick (its re-syncs re-simulate frames from the mocap's state) under OpenBLAS's Haswell
    (AVX2) and Prescott (SSE3) kernels: the simulated states agree to round-off over the whole clip
    (they differed by 1 cm from frame 332 on before the fix)."""
    clip = mocap_dir / "bandai_1_kick_normal_001.bvh"
    runs = {}
    for core in ("Haswell", "Prescott"):
        out = tmp_path / f"{core}.npy"
        env = {**os.environ, "OPENBLAS_CORETYPE": core, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        subprocess.run([sys.executable, "-c", CLEAN, str(clip), str(out)], env=env, check=True, timeout=600)
        runs[core] = np.load(out)
    assert runs["Haswell"].shape == runs["Prescott"].shape
    assert np.abs(runs["Haswell"] - runs["Prescott"]).max() < 1e-8


def test_the_reference_comes_out_the_same_wherever_its_arrays_land():
    """The generated walk's reference configurations computed 100 times over in one process, with
    arrays of random sizes held between the calls so that each call's arrays land elsewhere: bit
    for bit the same each time. Before the fix 18-88 % of the calls came out different (by up to
    4e-16 rad at once, 2e-13 in the cleaned motion)."""
    cleaner = Cleaner(procedural_walk(), CleanSettings(case="case2"))
    frames = bone_frames(cleaner.character, cleaner.clip)
    first, _ = project_configurations(cleaner.character, frames)
    sizes = np.random.default_rng(0).integers(1, 2000, (100, 8))
    for row in sizes:
        held = [np.empty(int(n)) for n in row]
        q, _ = project_configurations(cleaner.character, frames)
        del held
        assert np.array_equal(q, first)
