"""Volume, centre of mass and inertia of a closed triangle mesh of uniform density, whole or split
into skinned segments (one per bone), as the paper does (sec. 4.1) to give each bone its mass.

Integrals by the divergence theorem: a closed, outward-oriented triangle surface encloses the signed
sum of the tetrahedra (r, a, b, c) over its triangles, for any reference point r. For the tetrahedron
with corners r + p1, r + p2, r + p3 and volume v = p1 . (p2 x p3) / 6, relative to r:

    integral of x dV     = v (p1 + p2 + p3) / 4
    integral of x x^T dV = v / 20 (sum_i p_i p_i^T + s s^T),   s = p1 + p2 + p3

(Tonon 2004; the same closed forms as Mirtich 1996 and Eberly's "Polyhedral Mass Properties").
The inertia about the centre of mass c is I = rho (tr(C) 1 - C), C the second moment about c.

Segments. Each triangle goes whole to the segment that dominates its vertices: the largest sum over
its three corners of the per-vertex weights normalised to sum 1 (what the Armature modifier does
before blending). A hard split keeps every piece a plain surface patch and needs no clipping; its
cut follows mesh edges where the weights cross, which on a skinned limb is the ring around the joint.

The pieces are open along those cuts, so each cut is closed with a fan of triangles from its rim to
the rim's centroid (length-weighted edge midpoints; one fan per connected rim). Why this and not a
cone to one point per segment: a segment has a cut at each end, and a single apex would close the
far one with a cone through the limb, off by a third of a cylinder. A rim on a limb is a near-planar
loop, so the fan to its centroid is a near-flat cap across the joint, the natural place to cut.
Both sides of a cut are capped by the same fan in opposite orientations, so the caps cancel when the
segments are added: the volumes, first and second moments of the segments sum exactly to those of
the whole mesh, whatever the weights. With `fill_holes`, holes in an open mesh (a neck opening, a
sleeve end) are capped the same way.

Frames and units: positions in the mesh's frame and units (the caller converts to metres); the
centre of mass is in that frame; the inertia is about the centre of mass along that frame's axes.
Overlapping closed shells (clothing over a body) are counted twice; pass only the body.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_BLOCK = 8192  # triangles scored at a time in `dominant_segments`


@dataclass(frozen=True)
class MassProperties:
    """Rigid-body mass properties of a mesh or mesh segment.

    mass [kg]; volume [m^3]; com (3,) [m] in the mesh frame; inertia (3, 3) [kg m^2] about `com`,
    along the mesh frame's axes. At unit density mass equals volume (numerically, in kg).
    """

    mass: float
    volume: float
    com: np.ndarray
    inertia: np.ndarray

    def scaled(self, factor: float) -> MassProperties:
        """The same shape with its density multiplied by `factor` (mass and inertia scale)."""
        return MassProperties(self.mass * factor, self.volume, self.com.copy(), self.inertia * factor)


def mesh_mass_properties(
    vertices: np.ndarray, triangles: np.ndarray, density: float = 1.0, fill_holes: bool = False
) -> MassProperties:
    """Mass properties of a closed, outward-oriented triangle mesh of uniform `density` [kg/m^3].

    vertices (V, 3) [m]; triangles (T, 3) vertex indices, counter-clockwise seen from outside.
    Raises ValueError if the mesh is not closed (unless `fill_holes`), not consistently oriented,
    inside out or of zero volume.
    """
    vertices, triangles = _checked_mesh(vertices, triangles)
    labels = np.zeros(len(triangles), dtype=np.int64)
    volume, com, second = _piece_moments(vertices, triangles, labels, 1, fill_holes)
    _check_volumes(volume, ["mesh"])
    return _properties(volume[0], com[0], second[0], density)


def dominant_segments(triangles: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(T,) index of the segment each triangle belongs to: the largest sum over its corners of the
    vertex weights (V, S), each vertex's row normalised to sum 1. Raises ValueError for triangles
    whose corners carry no weight at all."""
    weights = np.asarray(weights, dtype=np.float64)
    triangles = np.asarray(triangles)
    totals = weights.sum(axis=1, keepdims=True)
    normalised = np.divide(weights, totals, out=np.zeros_like(weights), where=totals > 0)
    labels = np.empty(len(triangles), dtype=np.int64)
    unweighted = 0
    # In blocks: the scores are (triangles, segments), hundreds of MB at once for a full rig.
    for start in range(0, len(triangles), _BLOCK):
        block = triangles[start : start + _BLOCK]
        scores = normalised[block[:, 0]] + normalised[block[:, 1]] + normalised[block[:, 2]]
        labels[start : start + len(block)] = np.argmax(scores, axis=1)
        unweighted += int(np.count_nonzero(scores.max(axis=1, initial=0.0) <= 0))
    if unweighted:
        raise ValueError(
            f"{unweighted} triangles have no weight on any segment: weight them or leave them out"
        )
    return labels


def segment_mass_properties(
    vertices: np.ndarray,
    triangles: np.ndarray,
    weights: np.ndarray,
    segment_names: list[str],
    total_mass: float,
    fill_holes: bool = False,
) -> dict[str, MassProperties]:
    """Per-segment mass properties of a skinned mesh whose uniform density makes it `total_mass` [kg].

    vertices (V, 3) [m]; triangles (T, 3), outward-oriented; weights (V, S), column s the skin
    weights of segment `segment_names[s]`. Returns a dict in `segment_names` order. Raises
    ValueError for a segment that gets no triangle or no positive volume, an unweighted triangle,
    or a mesh that is not closed (unless `fill_holes`), not consistently oriented or inside out.
    """
    vertices, triangles = _checked_mesh(vertices, triangles)
    weights = np.asarray(weights, dtype=np.float64)
    names = list(segment_names)
    if weights.shape != (len(vertices), len(names)):
        raise ValueError(f"weights have shape {weights.shape}, expected ({len(vertices)}, {len(names)})")
    if len(set(names)) != len(names):
        raise ValueError("segment names must be unique")
    if not np.all(np.isfinite(weights)) or np.any(weights < 0):
        raise ValueError("weights must be finite and non-negative")
    labels = dominant_segments(triangles, weights)
    empty = [names[s] for s in np.setdiff1d(np.arange(len(names)), labels)]
    if empty:
        raise ValueError(f"segments with no triangle (no vertex weighted most to them): {', '.join(empty)}")
    volume, com, second = _piece_moments(vertices, triangles, labels, len(names), fill_holes)
    _check_volumes(volume, names)
    unit = {name: _properties(volume[s], com[s], second[s], 1.0) for s, name in enumerate(names)}
    return scale_to_total_mass(unit, total_mass)


def scale_to_total_mass(parts: dict[str, MassProperties], total_mass: float) -> dict[str, MassProperties]:
    """`parts` with every density multiplied by one factor so that their masses sum to `total_mass`
    [kg]. From unit density, that is the uniform density total mass / total volume."""
    if not total_mass > 0:
        raise ValueError(f"total mass must be positive, got {total_mass}")
    factor = total_mass / sum(part.mass for part in parts.values())
    return {name: part.scaled(factor) for name, part in parts.items()}


def _checked_mesh(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError("expected vertices (V, 3) and triangles (T, 3)")
    if len(triangles) == 0:
        raise ValueError("the mesh has no triangles")
    if triangles.min() < 0 or triangles.max() >= len(vertices):
        raise ValueError("triangle vertex indices out of range")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("vertices must be finite")
    return vertices, triangles


def _check_volumes(volume: np.ndarray, names: list[str]) -> None:
    if volume.sum() < 0:
        raise ValueError("the mesh is inside out (negative volume): its triangles face inwards")
    flat = [name for name, v in zip(names, volume, strict=True) if not v > 0]
    if flat:
        raise ValueError(f"zero or negative volume for: {', '.join(flat)}")


def _properties(volume: float, com: np.ndarray, second: np.ndarray, density: float) -> MassProperties:
    inertia = density * (np.trace(second) * np.eye(3) - second)
    return MassProperties(density * float(volume), float(volume), com, inertia)


def _piece_moments(
    vertices: np.ndarray, triangles: np.ndarray, labels: np.ndarray, n_pieces: int, fill_holes: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per piece (label) of the surface, closed by rim fans: volume (P,), centre of mass (P, 3) and
    second moment about it (P, 3, 3), all at unit density."""
    points, welded = _welded(vertices, triangles)
    solid = (welded[:, 0] != welded[:, 1]) & (welded[:, 1] != welded[:, 2]) & (welded[:, 2] != welded[:, 0])
    welded, labels = welded[solid], labels[solid]
    start = welded.reshape(-1)
    end = welded[:, [1, 2, 0]].reshape(-1)
    twin = _twin_edges(start, end, len(points))
    if not fill_holes and np.any(twin < 0):
        raise ValueError(
            f"the mesh is not closed: {np.count_nonzero(twin < 0)} edges border a hole "
            "(fill_holes caps each hole with a fan to its rim's centroid)"
        )
    edge_label = np.repeat(labels, 3)
    rim = (twin < 0) | (edge_label[np.maximum(twin, 0)] != edge_label)
    a, b = start[rim], end[rim]
    apex = _rim_centroids(points, a, b)
    corners = np.concatenate([points[welded], np.stack([apex, points[b], points[a]], axis=1)])
    owners = np.concatenate([labels, edge_label[rim]])
    return _moments(corners, owners, n_pieces)


def _welded(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct positions and the triangles over them: importers split vertices along UV and normal
    seams, which would otherwise look like holes."""
    points, inverse = np.unique(vertices, axis=0, return_inverse=True)
    return points, inverse.reshape(-1)[triangles]


def _twin_edges(start: np.ndarray, end: np.ndarray, n_points: int) -> np.ndarray:
    """For each directed edge, the index of the edge running the other way, or -1 on a hole."""
    key = start * n_points + end
    order = np.argsort(key)
    sorted_key = key[order]
    if np.any(sorted_key[1:] == sorted_key[:-1]):
        raise ValueError(
            "the mesh is not manifold or not consistently oriented (an edge is used twice in one direction)"
        )
    reverse = end * n_points + start
    at = np.minimum(np.searchsorted(sorted_key, reverse), len(key) - 1)
    return np.where(sorted_key[at] == reverse, order[at], -1)


def _rim_centroids(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(E, 3) for each rim edge a -> b, the length-weighted centroid of the connected rim it is on."""
    component = _connected_labels(a, b, len(points))
    _, rim_of_edge = np.unique(component, return_inverse=True)
    length = np.linalg.norm(points[b] - points[a], axis=1)
    middle = 0.5 * (points[a] + points[b]) * length[:, None]
    total = np.bincount(rim_of_edge, weights=length)
    centroid = np.stack([np.bincount(rim_of_edge, weights=middle[:, k]) for k in range(3)], axis=1)
    return (centroid / total[:, None])[rim_of_edge]


def _connected_labels(a: np.ndarray, b: np.ndarray, n_points: int) -> np.ndarray:
    """For each edge a - b, the smallest point index of its connected component (min-label
    propagation with pointer jumping, vectorised)."""
    label = np.arange(n_points)
    while True:
        lowest = np.minimum(label[a], label[b])
        new = label.copy()
        np.minimum.at(new, a, lowest)
        np.minimum.at(new, b, lowest)
        new = new[new]
        if np.array_equal(new, label):
            return label[a]
        label = new


def _moments(
    corners: np.ndarray, owners: np.ndarray, n_pieces: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sum the tetrahedra (r, corners) per owner, r the mean corner of the owner's triangles (near the
    piece, which keeps the products well conditioned far from the origin)."""
    count = np.bincount(owners, minlength=n_pieces)[:, None]
    reference = np.stack(
        [np.bincount(owners, weights=corners[:, :, k].sum(axis=1), minlength=n_pieces) for k in range(3)],
        axis=1,
    ) / (3 * np.maximum(count, 1))
    p = corners - reference[owners][:, None, :]
    v = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])) / 6.0
    s = p.sum(axis=1)
    first = v[:, None] * s / 4.0
    second = v[:, None, None] / 20.0 * (np.einsum("nki,nkj->nij", p, p) + s[:, :, None] * s[:, None, :])

    volume = np.bincount(owners, weights=v, minlength=n_pieces)
    moment = np.zeros((n_pieces, 3))
    np.add.at(moment, owners, first)
    second_ref = np.zeros((n_pieces, 3, 3))
    np.add.at(second_ref, owners, second)
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = moment / volume[:, None]
    second_com = second_ref - volume[:, None, None] * offset[:, :, None] * offset[:, None, :]
    return volume, reference + offset, second_com
