"""Shared fixtures: the mocap folder and a fresh, empty Blender scene."""

from __future__ import annotations

from pathlib import Path

import pytest

MOCAP_DIR = Path(__file__).resolve().parents[2] / "shared" / "mocap"


@pytest.fixture
def mocap_dir() -> Path:
    """The shared folder of real BVH clips; skips the test when it is absent."""
    if not MOCAP_DIR.is_dir():
        pytest.skip(f"mocap clips not found at {MOCAP_DIR}")
    return MOCAP_DIR


@pytest.fixture
def empty_scene():
    """Blender reset to factory settings with an empty scene, which is returned."""
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene
