"""The plain-array motion that crosses the line between Blender and the core.

Conventions (all Blender's, so that the add-on converts without reinterpreting):
- armature space: the armature object's local space, in its own units (not yet metres);
- `rest[b]`: bone b's rest matrix in armature space (Blender's `Bone.matrix_local`), 4x4;
- per frame, each bone's pose basis (Blender's `PoseBone.matrix_basis`) as a location, a unit
  quaternion (w, x, y, z) and a scale, all in the bone's rest frame;
- a bone's armature-space pose matrix is
  ``P[b] = P[parent] @ inv(rest[parent]) @ rest[b] @ basis[b]`` (``rest[b] @ basis[b]`` for a root),
  which is Blender's rule for bones that inherit rotation and scale and use local location.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass
class Skeleton:
    """Rest skeleton of an armature (armature space, armature units)."""

    names: list[str]
    parents: np.ndarray  # (B,) int, -1 for a root; a parent always precedes its children
    rest: np.ndarray  # (B, 4, 4) rest matrices (Bone.matrix_local)
    lengths: np.ndarray  # (B,) bone lengths; the tail is rest head + length * rest y axis

    def __post_init__(self) -> None:
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.rest = np.asarray(self.rest, dtype=np.float64)
        self.lengths = np.asarray(self.lengths, dtype=np.float64)
        n = len(self.names)
        if self.parents.shape != (n,) or self.rest.shape != (n, 4, 4) or self.lengths.shape != (n,):
            raise ValueError("skeleton arrays do not match the number of bone names")
        for b, p in enumerate(self.parents):
            if p >= b:
                raise ValueError(f"bone {self.names[b]!r} comes before its parent")

    def index(self, name: str) -> int:
        return self.names.index(name)

    def children(self, b: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == b)]

    @property
    def rest_heads(self) -> np.ndarray:
        """(B, 3) rest head positions, armature space."""
        return self.rest[:, :3, 3]

    @property
    def rest_tails(self) -> np.ndarray:
        """(B, 3) rest tail positions, armature space."""
        return self.rest[:, :3, 3] + self.rest[:, :3, 1] * self.lengths[:, None]


@dataclass
class Motion:
    """A skeleton and its pose basis per frame; frames are consecutive, `fps` per second."""

    skeleton: Skeleton
    locations: np.ndarray  # (F, B, 3) pose-basis translation, bone rest frame
    rotations: np.ndarray  # (F, B, 4) pose-basis unit quaternion (w, x, y, z)
    scales: np.ndarray  # (F, B, 3) pose-basis scale
    fps: float
    frame_start: int = 1
    world: np.ndarray = field(default_factory=lambda: np.eye(4))  # armature object matrix_world
    name: str = ""

    def __post_init__(self) -> None:
        self.locations = np.asarray(self.locations, dtype=np.float64)
        self.rotations = np.asarray(self.rotations, dtype=np.float64)
        self.scales = np.asarray(self.scales, dtype=np.float64)
        self.world = np.asarray(self.world, dtype=np.float64)
        f, b = self.locations.shape[:2]
        if b != len(self.skeleton.names):
            raise ValueError("motion arrays do not match the skeleton's bones")
        if self.rotations.shape != (f, b, 4) or self.scales.shape != (f, b, 3):
            raise ValueError("locations, rotations and scales must have the same frames and bones")
        if not self.fps > 0:
            raise ValueError(f"frame rate must be positive, got {self.fps}")

    @property
    def n_frames(self) -> int:
        return self.locations.shape[0]

    @property
    def n_bones(self) -> int:
        return self.locations.shape[1]

    @property
    def frame_end(self) -> int:
        return self.frame_start + self.n_frames - 1

    def basis_matrices(self) -> np.ndarray:
        """(F, B, 4, 4) pose-basis matrices, bone rest frame."""
        m = np.zeros((*self.locations.shape[:2], 4, 4))
        m[..., :3, :3] = quaternion_matrices(self.rotations) * self.scales[..., None, :]
        m[..., :3, 3] = self.locations
        m[..., 3, 3] = 1.0
        return m

    def pose_matrices(self) -> np.ndarray:
        """(F, B, 4, 4) bone pose matrices in armature space (Blender's `PoseBone.matrix`)."""
        sk = self.skeleton
        basis = self.basis_matrices()
        offsets = np.empty_like(sk.rest)
        for b, p in enumerate(sk.parents):
            offsets[b] = sk.rest[b] if p < 0 else np.linalg.inv(sk.rest[p]) @ sk.rest[b]
        pose = np.empty_like(basis)
        for b, p in enumerate(sk.parents):
            local = offsets[b] @ basis[:, b]
            pose[:, b] = local if p < 0 else pose[:, p] @ local
        return pose

    def world_heads(self) -> np.ndarray:
        """(F, B, 3) bone head positions in world space (armature units times object scale)."""
        pose = self.world @ self.pose_matrices()
        return pose[..., :3, 3]


def quaternion_matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) given as (w, x, y, z); normalises."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quaternions_from_matrices(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) as (w, x, y, z) of rotation matrices (..., 3, 3)."""
    xyzw = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat()
    return np.roll(xyzw, 1, axis=-1).reshape(*m.shape[:-2], 4)
