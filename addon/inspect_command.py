"""`footcontact inspect FILE...`: read each file through Blender and report how physical it is."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from ..core.inspection import Inspection, inspect_motion
from .action_io import read_motion
from .mesh_read import deformed_meshes, read_skinned_mesh
from .scene_import import load_armature


def inspect_file(path: Path, fps: float | None = None, mass: float | None = None) -> Inspection:
    """Load `path`, read its armature's action and inspect it (the mesh gives masses when skinned)."""
    obj = load_armature(path)
    motion = read_motion(obj, fps=fps)
    motion.name = Path(path).stem
    return inspect_motion(motion, fps=fps, total_mass=mass, segment_inertias=mesh_inertias(obj))


def run_inspect(
    paths: list[Path], fps: float | None, mass: float | None, as_json: bool, log: Callable[[str], None]
) -> int:
    """Inspect every file; prints a summary per file (or one JSON document). Returns failures."""
    reports, failures = {}, 0
    for path in paths:
        try:
            reports[str(path)] = inspect_file(path, fps=fps, mass=mass).report()
        except ValueError as err:  # RigError, PresetError and unreadable files are all ValueErrors
            failures += 1
            reports[str(path)] = {"error": str(err)}
        if not as_json:
            log(_summary(path, reports[str(path)]))
    if as_json:
        log(json.dumps(reports, indent=2))
    return failures


def mesh_inertias(obj) -> dict | None:
    """Per-bone (volume, com, inertia) from the meshes the armature deforms, or None."""
    if not deformed_meshes(obj):
        return None
    from ..core.mesh_inertia import segment_mass_properties

    mesh = read_skinned_mesh(obj)
    parts = segment_mass_properties(
        mesh.vertices, mesh.triangles, mesh.weights, mesh.group_names, 1.0, fill_holes=True
    )
    return {name: (p.volume, p.com, p.inertia / max(p.mass, 1e-12) * p.volume) for name, p in parts.items()}


def _summary(path: Path, r: dict) -> str:
    if "error" in r:
        return f"{path}: cannot inspect: {r['error']}"
    clip, ghost = r["clip"], r["ghost_force"]
    lines = [
        f"{path}",
        f"  rig        {len(r['rig'])} roles: pelvis {r['rig'].get('pelvis')}, "
        f"feet {r['rig'].get('left_foot')} / {r['rig'].get('right_foot')}",
        f"  character  {r['dof']} DOF, {r['total_mass_kg']:.1f} kg, stature {r['stature_m']:.2f} m, "
        f"units x{r['units_to_m']:g} to metres",
        "  masses     " + ", ".join(f"{k} {v:.2f}" for k, v in r["segment_masses_kg"].items()),
        "  feet       "
        + ", ".join(
            f"{side}: {f['points']} points ({f['grid'][0]}x{f['grid'][1]}), "
            f"{f['length_m'] * 100:.0f}x{f['width_m'] * 100:.0f} cm, "
            f"down {f['down_fraction'] * 100:.0f}% in {f['contact_spans']} spans"
            for side, f in r["feet"].items()
        ),
        f"  clip       {clip['frames']} frames at {clip['fps']:g} fps ({clip['duration_s']:.2f} s); "
        f"root speed "
        f"p50 {clip['root_speed']['p50']:.2f} p95 {clip['root_speed']['p95']:.2f} m/s; foot speed "
        f"p50 {clip['foot_speed']['p50']:.2f} p95 {clip['foot_speed']['p95']:.2f} m/s; "
        f"{r['flight_frames']} flight frames",
        f"  ghost      median {ghost['median_pct']:.1f}%, p95 {ghost['p95_pct']:.1f}%, "
        f"max {ghost['max_pct']:.1f}% of body weight",
        "  residual   "
        + ", ".join(
            f"{j} {v['mean_deg']:.1f}/{v['max_deg']:.1f} deg" for j, v in r["projection_residual"].items()
        ),
    ]
    if clip["frame_rate_warning"]:
        lines.append(f"  WARNING    {clip['frame_rate_warning']}")
    return "\n".join(lines)
