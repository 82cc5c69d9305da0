"""What `footcontact inspect` tells about a clip before anything is fixed.

The rig map, the simulated character (DOF, masses, feet), clip statistics with the frame-rate check,
the projection residual of the reference, its contact schedule and its ghost force: how much of
the root wrench no ground force inside the friction cones could have supplied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .character import Character, build_character
from .clip_stats import ClipStats, clip_stats
from .contact_cases import load_case
from .contact_schedule import ContactSchedule, detect_contacts
from .ghost_force import GhostForce, ghost_force
from .motion import Motion
from .point_kinematics import point_tracks
from .reference import Reference, build_reference
from .rig import RigMap, detect_rig


@dataclass
class Inspection:
    rig: RigMap
    character: Character
    reference: Reference
    stats: ClipStats
    schedule: ContactSchedule
    ghost: GhostForce

    def report(self) -> dict:
        """Plain JSON-ready summary: names, counts and numbers (kg, m, m/s, % body weight, degrees)."""
        ch, sk = self.character, self.character.skeleton
        feet = {}
        for side, plate in ch.feet.items():
            summary = self.schedule.foot(side)
            feet[side] = {
                "points": len(plate.frames),
                "grid": list(plate.shape),
                "length_m": plate.length,
                "width_m": plate.width,
                "contact_spans": len(summary.spans),
                "down_fraction": float(summary.active.mean()),
            }
        residual = {
            joint: {"mean_deg": float(np.degrees(mean)), "max_deg": float(np.degrees(peak))}
            for joint, (mean, peak) in self.reference.residual_summary().items()
            if peak > 0
        }
        return {
            "rig": {role: sk.names[b] for role, b in self.rig.bones().items()},
            "rig_notes": list(self.rig.notes),
            "dof": ch.dof,
            "total_mass_kg": ch.total_mass,
            "segment_masses_kg": ch.masses,
            "units_to_m": ch.scale,
            "stature_m": ch.stature,
            "ground_height_m": ch.ground_height,
            "feet": feet,
            "clip": self.stats.as_dict(),
            "flight_frames": int(self.schedule.flight.sum()),
            "projection_residual": residual,
            "ghost_force": self.ghost.summary(),
        }


def inspect_motion(
    motion: Motion,
    fps: float | None = None,
    total_mass: float | None = None,
    rig_map: dict[str, str] | None = None,
    case: str = "case1",
    segment_inertias: dict | None = None,
) -> Inspection:
    """Build the character and its reference for `motion` and measure them (see the module doc)."""
    rig = detect_rig(motion.skeleton, rig_map=rig_map, pose=motion.pose_matrices()[0])
    character = build_character(motion, rig, total_mass=total_mass, segment_inertias=segment_inertias)
    reference = build_reference(character, motion, fps=fps)
    frames, names, feet = foot_points(character)
    positions = frame_trajectories(character.model, reference.q, frames)
    schedule = detect_contacts(positions, reference.fps, names, feet, ground=character.ground_height)
    friction = load_case(case).mu
    ghost = ghost_force(
        character.model, reference.q, reference.v, reference.a, frames, schedule.active, friction
    )
    root = reference.q[:, :3]
    stats = clip_stats(root, positions, reference.fps)
    return Inspection(rig, character, reference, stats, schedule, ghost)


def foot_points(character: Character) -> tuple[list[int], list[str], list[str]]:
    """Pinocchio frame ids, names and sides of every foot-plate point, left foot first."""
    frames, names, feet = [], [], []
    for side, plate in character.feet.items():
        for i, frame in enumerate(plate.frames):
            frames.append(int(frame))
            names.append(f"{side}_{i}")
            feet.append(side)
    return frames, names, feet


def frame_trajectories(model: pin.Model, q: np.ndarray, frames: list[int]) -> np.ndarray:
    """(F, P, 3) world positions [m] of Pinocchio `frames` along the configurations q (F, nq)."""
    joints = [model.frames[frame].parentJoint for frame in frames]
    return point_tracks(model, q, joints, [model.frames[frame].placement.translation for frame in frames])
