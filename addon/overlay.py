"""3D-viewport overlay of a physics result: ground reaction forces, centre of mass, ZMP, support polygon.

A force pushed from a point higher than the contact case's touch tolerance (a foot that carries
weight while it hovers: no velocity cone holds it there) is drawn in its own colour.

The arrays come from the last clean and are kept in `RESULTS`, keyed by the result action's name
(they are large and derived, so they are not saved with the file). The geometry of one frame
(line segments in Blender world coordinates) is a pure function, `frame_lines`; the draw handler
only hands its output to `gpu`.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..core.metrics import motion_series
from ..core.pipeline import CleanResult
from .contact_strip import shown_result

COLOURS = {
    "forces": (0.2, 0.9, 1.0, 1.0),
    "forces_above": (1.0, 0.5, 0.1, 1.0),  # pushed from above the touch tolerance
    "support": (1.0, 0.85, 0.2, 1.0),
    "com": (1.0, 1.0, 1.0, 1.0),
    "zmp": (1.0, 0.3, 0.3, 1.0),
}
_ARROW_HEAD = 0.15  # of the arrow's length
_MARKER = 0.04  # [m], half size of the COM and ZMP crosses


@dataclass
class ResultFrames:
    """Per simulated frame (F), in Blender world coordinates: contact forces `forces` (F, P, 3)
    [N] acting at `points` (F, P, 3), `above` (F, P) where those are higher than the touch tolerance,
    centre of mass `com` (F, 3), zero-moment point `zmp` (F, 3)
    on the ground (NaN where the ground would have to pull), support points `support` (K_f, 3)
    per frame; `first_frame` the frame number of the first; `body_weight` [N]; `metre` the world
    units in a metre."""

    first_frame: int
    forces: np.ndarray
    points: np.ndarray
    above: np.ndarray
    com: np.ndarray
    zmp: np.ndarray
    support: list[np.ndarray]
    body_weight: float
    metre: float


RESULTS: dict[str, ResultFrames] = {}


def result_frames(result: CleanResult) -> ResultFrames:
    """The overlay arrays of a clean: forces from the simulation, COM, ZMP and support points as
    the metrics measure them on the simulated motion, moved from the model world to Blender's."""
    character, sim = result.character, result.simulation
    series = motion_series(character, sim.q, result.reference.fps)
    to_world = np.linalg.inv(character.world_to_model)
    ground = character.ground_height

    def world(points: np.ndarray) -> np.ndarray:
        return points @ to_world[:3, :3].T + to_world[:3, 3]

    zmp = np.column_stack([series.zmp, np.full(len(series.zmp), ground)])
    support = [world(np.column_stack([p, np.full(len(p), ground)])) for p in series.polygons]
    return ResultFrames(
        first_frame=result.motion.frame_start + result.first_frame,
        forces=sim.forces.copy(),
        points=world(sim.force_positions),
        above=sim.force_positions[..., 2] > ground + result.support["touch_tolerance_mm"] / 1000.0,
        com=world(series.wrench.com),
        zmp=world(zmp),
        support=support,
        body_weight=series.body_weight,
        metre=float(to_world[0, 0]),
    )


def arrow_segments(origins: np.ndarray, vectors: np.ndarray, head: float = _ARROW_HEAD) -> np.ndarray:
    """Line-segment vertex pairs (6 K, 3) of arrows from `origins` (K, 3) along `vectors` (K, 3):
    the shaft and two head strokes, `head` of the length long, in the plane of the arrow and the
    world's x or y axis. Zero vectors draw nothing."""
    origins, vectors = np.asarray(origins, float), np.asarray(vectors, float)
    length = np.linalg.norm(vectors, axis=1)
    keep = length > 1e-9
    origins, vectors, length = origins[keep], vectors[keep], length[keep]
    tips = origins + vectors
    axis = vectors / length[:, None]
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    side = np.cross(axis, helper)
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    back = tips - head * vectors
    spread = 0.5 * head * length[:, None] * side
    out = np.stack([origins, tips, tips, back + spread, tips, back - spread], axis=1)
    return out.reshape(-1, 3)


def cross_segments(centre: np.ndarray, size: float) -> np.ndarray:
    """Vertex pairs (6, 3) of a 3D cross of half size `size` at `centre` (none when NaN)."""
    centre = np.asarray(centre, float)
    if not np.all(np.isfinite(centre)):
        return np.zeros((0, 3))
    offsets = np.repeat(np.eye(3) * size, 2, axis=0) * np.tile([[1.0], [-1.0]], (3, 1))
    return centre + offsets


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Corners (K, 2) of the 2D convex hull of `points` (N, 2), counter-clockwise (Andrew's
    monotone chain; one or two points for a degenerate set)."""
    pts = sorted({(float(x), float(y)) for x, y in np.asarray(points, float).reshape(-1, 2)})
    if len(pts) < 3:
        return np.asarray(pts, float).reshape(-1, 2)

    def half(sequence):
        chain: list[tuple[float, float]] = []
        for p in sequence:
            while len(chain) >= 2 and _turn(chain[-2], chain[-1], p) <= 0:
                chain.pop()
            chain.append(p)
        return chain[:-1]

    return np.asarray(half(pts) + half(reversed(pts)), float)


def _turn(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def polygon_segments(points: np.ndarray) -> np.ndarray:
    """Vertex pairs (2 K, 3) of the closed outline of the convex hull of `points` (N, 3) seen from
    above, at their mean height."""
    points = np.asarray(points, float).reshape(-1, 3)
    hull = convex_hull(points[:, :2])
    if len(hull) < 2:
        return np.zeros((0, 3))
    corners = np.column_stack([hull, np.full(len(hull), points[:, 2].mean())])
    return np.stack([corners, np.roll(corners, -1, axis=0)], axis=1).reshape(-1, 3)


def frame_lines(frames: ResultFrames, frame: int, arrow_length: float) -> dict[str, np.ndarray]:
    """Line-segment vertex pairs per overlay element (`COLOURS` keys) at frame number `frame`;
    empty outside the simulated frames. A force equal to the body weight is `arrow_length` [m]."""
    f = frame - frames.first_frame
    if not 0 <= f < len(frames.forces):
        return {}
    scale = arrow_length * frames.metre / frames.body_weight
    size = _MARKER * frames.metre
    above, points, forces = frames.above[f], frames.points[f], frames.forces[f] * scale
    return {
        "forces": arrow_segments(points[~above], forces[~above]),
        "forces_above": arrow_segments(points[above], forces[above]),
        "support": polygon_segments(frames.support[f]),
        "com": cross_segments(frames.com[f], size),
        "zmp": cross_segments(frames.zmp[f], size),
    }


def _draw_overlay() -> None:
    context = bpy.context
    settings = getattr(context.scene, "foot_contact", None)
    if settings is None or not settings.show_overlay:
        return
    result = shown_result(context.active_object)
    frames = RESULTS.get(result.name) if result is not None else None
    if frames is None:
        return
    lines = frame_lines(frames, context.scene.frame_current, settings.force_scale)
    shader = gpu.shader.from_builtin("POLYLINE_UNIFORM_COLOR")
    shader.uniform_float("viewportSize", (context.region.width, context.region.height))
    shader.uniform_float("lineWidth", 2.0 * context.preferences.view.ui_scale)
    gpu.state.blend_set("ALPHA")
    gpu.state.depth_test_set("NONE")  # forces and markers sit under the feet: keep them visible
    for name, vertices in lines.items():
        if len(vertices):
            shader.uniform_float("color", COLOURS[name])
            batch_for_shader(shader, "LINES", {"pos": vertices.astype(np.float32)}).draw(shader)
    gpu.state.blend_set("NONE")


_handles: list = []


def register() -> None:
    _handles.append(bpy.types.SpaceView3D.draw_handler_add(_draw_overlay, (), "WINDOW", "POST_VIEW"))


def unregister() -> None:
    while _handles:
        bpy.types.SpaceView3D.draw_handler_remove(_handles.pop(), "WINDOW")
    RESULTS.clear()
