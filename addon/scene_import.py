"""Load a BVH, FBX or .blend file into a fresh scene with Blender's own importers."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import bpy

SUFFIXES = (".bvh", ".fbx", ".blend")
_AGAIN = "; it is damaged or cut short: export it again"


def load_armature(path: str | Path, armature: str | None = None) -> bpy.types.Object:
    """Reset to an empty scene, load `path`, and return the armature to work on.

    For a .blend file, `armature` names the object; without it, the first armature with an action.
    The scene's frame rate is the file's (BVH: its frame time; FBX: its header; .blend: the scene's).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f"{path.name}: unsupported file type '{suffix}' (use one of {', '.join(SUFFIXES)})")
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise ValueError(f"{path.name}: the file is empty (0 bytes); export it again")
    if suffix == ".bvh":
        check_bvh_numbers(path)
    try:
        with _native_output_silenced():
            result = _import(path, suffix)
    except RuntimeError as err:  # the importers report errors by raising from the operator
        lines = [ln.strip() for ln in str(err).splitlines() if ln.strip() and not ln.startswith("Location:")]
        reason = lines[-1] if lines else "unreadable"
        message = f"{path.name}: Blender's importer could not read the file ({reason}){_AGAIN}"
        raise ValueError(message) from None
    if result != {"FINISHED"}:
        raise ValueError(f"{path.name}: Blender's importer could not read the file{_AGAIN}")
    candidates = [ob for ob in bpy.context.scene.objects if ob.type == "ARMATURE"]
    if armature is not None:
        candidates = [ob for ob in candidates if ob.name == armature]
        if not candidates:
            raise ValueError(f"{path.name}: no armature named '{armature}'")
    animated = [ob for ob in candidates if ob.animation_data and ob.animation_data.action]
    if not animated:
        raise ValueError(f"{path.name}: no armature with an action (import a file with animation)")
    obj = animated[0]
    bpy.context.view_layer.objects.active = obj
    return obj


def check_bvh_numbers(path: Path) -> None:
    """ValueError naming the joint, channel and frame of the first NaN or infinite value in a BVH's
    motion: Blender's importer would silently key it as a zero rotation or offset."""
    with open(path, encoding="utf-8", errors="replace") as text:
        motion = text.read().partition("MOTION")[2].lower()
    if "nan" not in motion and "inf" not in motion:  # the usual case: no per-word pass
        return
    channels: list[tuple[str, str]] = []
    joint = ""
    with open(path, encoding="utf-8", errors="replace") as lines:
        for line in lines:
            words = line.split()
            if words[:1] == ["MOTION"]:
                break
            if words[:1] in (["ROOT"], ["JOINT"]) and len(words) > 1:
                joint = words[1]
            elif words[:1] == ["CHANNELS"]:
                channels += [(joint, channel) for channel in words[2:]]
        frame = 0
        for line in lines:
            if line.startswith(("Frames:", "Frame Time:")) or not line.strip():
                continue
            frame += 1
            for (joint, channel), word in zip(channels, line.split(), strict=False):
                if word.lower().lstrip("+-") in ("nan", "inf", "infinity"):
                    raise ValueError(
                        f"{path.name}: joint '{joint}' has a {word} value ({channel}) on frame {frame}, "
                        "which Blender's importer would read as 0; fix the file and export it again"
                    )


def _import(path: Path, suffix: str) -> set[str]:
    if suffix == ".blend":
        return bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
    # the factory startup scene, emptied; unlike read_factory_settings it leaves the preferences
    # and add-ons as they are (10 ms a file against 55)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    if suffix == ".bvh":
        return bpy.ops.import_anim.bvh(
            filepath=str(path), rotate_mode="NATIVE", update_scene_fps=True, update_scene_duration=True
        )
    return bpy.ops.import_scene.fbx(filepath=str(path), use_anim=True)


@contextlib.contextmanager
def _native_output_silenced() -> Iterator[None]:
    """Silence what the importers print (progress, and on a bad file Blender's own traceback, which
    the caller turns into one line) at the file-descriptor level, where Blender's C code writes too."""
    _flush_all()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        try:
            yield
        finally:
            _flush_all()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)


def _flush_all() -> None:
    """Flush Python's streams and C's stdio buffers (Blender prints through both)."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    ctypes.CDLL(None).fflush(None)
