"""Operators: clean the active armature's action (modal, in chunks), analyse it, switch results.

A clean reads the source action into arrays when it starts, simulates them in chunks of about
`TICK_SECONDS` (a window-manager timer drives the chunks, so Blender stays responsive), and only
writes when the last frame is done: cancelling before that leaves the file exactly as it was,
and the single write at the end is the operator's one undo step. In background mode there is no
event loop; `execute` runs the same chunks back to back.

Whatever goes wrong reaches the user as one line (`user_message`), never a traceback (Blender's
`--debug` prints it to the console too), and leaves the file as it was: a bake that fails half-way
is rolled back (`_rolled_back_on_error`).
"""

from __future__ import annotations

import sys
import time
import traceback
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import ClassVar

import bpy
import numpy as np

from ..core.clip_stats import clip_stats
from ..core.contact_schedule import frame_runs
from ..core.inspection import foot_points, frame_trajectories
from ..core.motion import Motion
from ..core.pipeline import FOOT_SIDES, Cleaner, CleanResult, CleanSettings
from .action_io import action_api, read_motion, write_action
from .contact_strip import (
    RESULT_KEY,
    SCHEDULE_KEY,
    SOURCE_KEY,
    is_result,
    overrides_for,
    result_track,
    source_action,
    tag_redraw,
    write_track,
)
from .inspect_command import mesh_inertias
from .overlay import RESULTS, result_frames
from .properties import FootContactSettings

TICK_SECONDS = 0.05
REPORT_KEY = "foot_contact_report"
SETTLED = "settled_"  # prefix of the stored report's keys from core.foot_settle.SettleRecord.summary
HELD = "held_heading_"  # prefix of the stored report's per-foot held turns [deg] (Case 2's planted feet)
FPS_WARNING_KEY = "foot_contact_fps_warning"


@dataclass
class CleanJob:
    """A clean in progress: the core's resumable `Cleaner` and the names of what it will write to
    (names, not references: the user may edit, undo or delete while it runs)."""

    object_name: str
    source_name: str
    cleaner: Cleaner
    fps_warning: str | None
    use_nla: bool
    started: float

    @property
    def done(self) -> bool:
        return self.cleaner.done

    def step(self, budget: float) -> None:
        """Simulate frames for about `budget` [s] (at least one frame)."""
        deadline = time.perf_counter() + budget
        self.cleaner.advance(1)
        while not self.cleaner.done and time.perf_counter() < deadline:
            self.cleaner.advance(1)

    def frames_done(self) -> tuple[int, int]:
        sim = self.cleaner.simulation
        return sim.frame, sim.reference.n_frames


def start_job(context: bpy.types.Context) -> CleanJob:
    """Read the active armature's source action and set up the core; changes nothing in the file.
    Raises ValueError (a one-line reason) on input the core cannot use."""
    obj, settings = context.active_object, context.scene.foot_contact
    fps = settings.fps if settings.use_fps_override else None
    motion, source = _read_source(obj, fps)
    clean = CleanSettings(
        case=settings.case,
        total_mass=settings.total_mass,
        mu=settings.mu,
        fps=fps,
        frames=_frame_range(settings, context.scene, motion.frame_start, motion.frame_end),
        rig_map=settings.rig_map(),
        contact_overrides=overrides_for(source, motion.frame_start, motion.n_frames),
        blend_frames=settings.blend_frames,
        character={"sex": settings.sex.lower()},
        simulation=settings.simulation_preset.strip() or "default",
        planner=settings.use_planner,
    )
    _check_writable(obj, motion)
    cleaner = Cleaner(motion, clean, segment_inertias=mesh_inertias(obj))
    # CleanSettings names a simulation preset; the loop reads its step rate afresh every frame, the
    # result its settle switch when the simulation is done.
    cleaner.simulation.settings["step_rate"] = settings.step_rate
    cleaner.simulation.settings["settle"]["enabled"] = settings.settle_feet
    warning = frame_rate_warning(cleaner)
    return CleanJob(obj.name, source.name, cleaner, warning, settings.use_nla, time.perf_counter())


def frame_rate_warning(cleaner: Cleaner) -> str | None:
    """The clip-statistics warning that the frame rate is implausible for a human, or None."""
    character, reference = cleaner.character, cleaner.reference
    positions = frame_trajectories(character.model, reference.q, foot_points(character)[0])
    return clip_stats(reference.q[:, :3], positions, reference.fps).frame_rate_warning


def finish_job(context: bpy.types.Context, job: CleanJob) -> str:
    """Bake the finished job as the new action '<source>.physics' and return the report line.
    Raises ValueError, having changed nothing, when the armature can no longer take it; any other
    error while baking is rolled back before it propagates."""
    obj, source = bpy.data.objects.get(job.object_name), bpy.data.actions.get(job.source_name)
    if obj is None or source is None:
        raise ValueError("the armature or its action was removed while cleaning; nothing was written")
    result = job.cleaner.result()
    _check_writable(obj, result.motion)  # before the first change: a failure leaves nothing half-done
    seconds = time.perf_counter() - job.started
    summary = _summary(result, result.metrics(full=False), job.cleaner.settings.case, seconds)
    frames = result_frames(result)
    name = f"{source.name}.physics"
    previous = bpy.data.actions.get(source.get(RESULT_KEY, ""))
    with _rolled_back_on_error(obj, source):
        store_analysis(source, job)
        assign_action(obj, source)
        physics = write_action(obj, result.motion, name)  # '.001' while an earlier result holds the name
        physics[SOURCE_KEY] = source
        physics[REPORT_KEY] = summary
        if job.use_nla:
            _to_nla(obj, physics)
    # Past the last step that can fail: drop the earlier result, give the new one its name.
    if previous is not None:
        _replace(obj, previous)
    physics.name = name
    source[RESULT_KEY] = physics.name
    _forget_removed_results()
    RESULTS[physics.name] = frames
    if job.cleaner.settings.fps:
        render, fps = context.scene.render, job.cleaner.settings.fps
        render.fps, render.fps_base = round(fps), round(fps) / fps
    return report_line(physics.name, physics[REPORT_KEY])


def store_analysis(source: bpy.types.Action, job: CleanJob) -> None:
    """Keep the schedule the core uses and the frame-rate check (with the rate it judged) with the
    source action."""
    cleaner = job.cleaner
    down = [cleaner.schedule.foot(side).active for side in FOOT_SIDES]
    first = cleaner.source.frame_start + cleaner.first_frame
    write_track(source, SCHEDULE_KEY, first, np.column_stack(down).astype(int))
    source[FPS_WARNING_KEY] = {"fps": cleaner.reference.fps, "text": job.fps_warning or ""}


def assign_action(obj: bpy.types.Object, action: bpy.types.Action) -> None:
    """Make `action` the active action of `obj`, on a slot suited to it (Blender 4.4+)."""
    anim = obj.animation_data_create()
    anim.action = action
    if action_api() == "slotted" and anim.action_slot is None and anim.action_suitable_slots:
        anim.action_slot = anim.action_suitable_slots[0]


def report_line(name: str, r: Mapping) -> str:
    """One line with the key numbers of a stored report, and the frames where the simulation
    recovered: re-synced to the mocap (after a fall or a step the QP could not solve), solved by OSQP
    after DAQP failed, or solved with constraints relaxed."""
    frames = {key: list(r.get(f"{key}_frames", ())) for key in ("resynced", "failed", "relaxed")}
    ends = r.get("end_drifts", 0)  # a drift still going at the last frame, undone (fall.at_end)
    recovered = [
        f"{r['resynced']} re-synced{frame_list(frames['resynced'])} ({r['falls']} falls, "
        + (f"{ends} end drift{'s' if ends != 1 else ''} undone, " if ends else "")
        + f"{r.get('failed', 0)} failed solves{frame_list(frames['failed'])})"
    ]
    blended = list(r.get("blended_frames", ()))
    if blended:  # the motion runs smoothly into each re-sync: these frames are not simulated as they are
        recovered.append(f"{len(blended)} blended into them{frame_list(blended)}")
    fallback = list(r.get("fallback_frames", ()))
    if fallback:  # DAQP failed there and OSQP solved the same step, nothing relaxed
        recovered.append(f"{len(fallback)} solved by OSQP after DAQP failed{frame_list(fallback)}")
    if r.get("relaxed", 0):
        recovered.append(f"{r['relaxed']} relaxed{frame_list(frames['relaxed'])}")
    floor = list(r.get("floor_frames", ()))
    if floor:  # lying or sitting: not modelled, the source's keys stay
        recovered.append(f"{len(floor)} on the floor kept as they were{frame_list(floor)}")
    return (
        f"'{name}': frames {r['first']}-{r['last']} in {r['seconds']:.1f} s, {', '.join(recovered)}; skate "
        f"{r['skate_before']:.1f} -> {r['skate_after']:.1f} mm, penetration "
        f"{r['penetrate_before']:.1f} -> {r['penetrate_after']:.1f} mm, ZMP out "
        f"{r['zmp_out_before']:.0f}% -> {r['zmp_out_after']:.0f}%"
    )


def touchdown_line(r: Mapping) -> str:
    """When the cleaned feet land against the mocap's touchdowns, from a stored report."""
    mean, latest = r["touchdowns_mean_delay_frames"], r["touchdowns_max_delay_frames"]
    when = "on time" if abs(mean) < 0.5 else f"{abs(mean):.1f} frames {'late' if mean > 0 else 'early'}"
    missed = int(r["touchdowns_missed"])
    return f"{int(r['touchdowns_count'])} touchdowns {when} on average (latest {latest:+.0f})" + (
        f", {missed} never down" if missed else ""
    )


def held_line(r: Mapping) -> str | None:
    """How far the plan held each planted foot off the mocap's heading, from a stored report; None
    when it held none (a case whose planted feet may turn)."""
    held = {key[len(HELD) : -len("_deg")]: value for key, value in r.items() if key.startswith(HELD)}
    if not held:
        return None
    turns = ", ".join(f"{side} {turn:.0f}\N{DEGREE SIGN}" for side, turn in sorted(held.items()))
    return f"Planted feet held off the mocap's heading by up to {turns}"


def frame_list(frames: Sequence[int], most: int = 6) -> str:
    """' at 3, 7-9, 12' for frame numbers (runs of consecutive frames as ranges, at most `most` of
    them, then how many more frames); '' for none."""
    runs = frame_runs(frames)
    if not runs:
        return ""
    shown = [f"{a}" if a == b else f"{a}-{b}" for a, b in runs[:most]]
    rest = sum(b - a + 1 for a, b in runs[most:])
    return " at " + ", ".join(shown) + (f" and {rest} more" if rest else "")


def user_message(err: Exception) -> str:
    """The one line the user sees for `err`. A ValueError is a known problem with the input or the
    settings, whose message already says what is wrong and what to do; anything else is a fault of
    this add-on, named by its type (numpy's LinAlgError is a ValueError, yet says nothing to a user)."""
    text = " ".join(str(err).split()) or "no message"
    if isinstance(err, ValueError) and not isinstance(err, np.linalg.LinAlgError):
        return text
    return f"internal error ({type(err).__name__}: {text}); nothing was changed, please report it"


def _failed(operator: bpy.types.Operator, err: Exception) -> set[str]:
    """Report `err` as one error line; CANCELLED."""
    _debug_traceback(err)
    operator.report({"ERROR"}, user_message(err))
    return {"CANCELLED"}


def _debug_traceback(err: Exception) -> None:
    """The traceback of `err` on stderr, only when Blender runs with --debug."""
    if bpy.app.debug:
        traceback.print_exception(err, file=sys.stderr)


@contextmanager
def _rolled_back_on_error(obj: bpy.types.Object, source: bpy.types.Action) -> Iterator[None]:
    """Undo what the bake did when it raises: the actions and NLA tracks it made, the source's
    custom properties and fake user, the action (and slot) the armature played."""
    actions = {action.as_pointer() for action in bpy.data.actions}
    props = {key: _plain_property(source[key]) for key in source.keys()}
    fake_user = source.use_fake_user
    anim = obj.animation_data
    shown = (anim.action, anim.action_slot if action_api() == "slotted" else None) if anim else None
    tracks = len(anim.nla_tracks) if anim else 0
    try:
        yield
    except BaseException:
        anim = obj.animation_data
        if anim is not None:
            while len(anim.nla_tracks) > tracks:
                anim.nla_tracks.remove(anim.nla_tracks[-1])
            anim.action = shown[0] if shown else None
            if shown and shown[1] is not None:
                anim.action_slot = shown[1]
        for action in [a for a in bpy.data.actions if a.as_pointer() not in actions]:
            bpy.data.actions.remove(action)
        for key in [key for key in source.keys() if key not in props]:
            del source[key]
        for key, value in props.items():
            source[key] = value
        source.use_fake_user = fake_user
        raise


def _plain_property(value):
    """An ID property as a plain Python value (groups and arrays copied), to put back later."""
    for copy in ("to_dict", "to_list"):
        if hasattr(value, copy):
            return getattr(value, copy)()
    return value


def _forget_removed_results() -> None:
    """Drop the overlay arrays of results whose action is gone (removed, or of another file), so a
    session that cleans many clips keeps only what it can still show."""
    for name in [name for name in RESULTS if name not in bpy.data.actions]:
        del RESULTS[name]


def _summary(result: CleanResult, numbers: dict, case: str, seconds: float) -> dict:
    report = result.report(metrics=False)
    first = result.motion.frame_start + result.first_frame
    before, after = numbers["before"], numbers["after"]
    return {
        "case": case,
        "first": first,
        "last": first + report["frames"] - 1,
        "frames": report["frames"],
        "fps": report["fps"],
        "seconds": seconds,
        "resynced": len(report["resynced_frames"]),
        "falls": len(report["fall_frames"]),
        "end_drifts": len(report["end_drift_frames"]),
        "failed": len(report["failed_frames"]),
        "relaxed": len(report["relaxed_frames"]),
        "resynced_frames": report["resynced_frames"],
        "blended_frames": report["blended_frames"],
        "fall_frames": report["fall_frames"],
        "end_drift_frames": report["end_drift_frames"],
        "fallback_frames": report["fallback_frames"],
        "failed_frames": report["failed_frames"],
        "relaxed_frames": sorted(int(f) for f in report["relaxed_frames"]),
        "floor_frames": report["floor_frames"],
        **{
            f"{key}_{when}": float(values[f"{key}_{unit}"])
            for key, unit in (("skate", "mm"), ("penetrate", "mm"), ("zmp_out", "pct"))
            for when, values in (("before", before), ("after", after))
        },
        "rms_local_mm": float(numbers["tracking"]["rms_local_mm"]),
        **{key: float(value) for key, value in report["ground_support"].items()},
        **{f"touchdowns_{key}": float(value) for key, value in report["touchdowns"].items()},
        **{f"{SETTLED}{key}": float(value) for key, value in (report["settled_feet"] or {}).items()},
        **{f"{HELD}{side}_deg": float(turn) for side, turn in (report["held_headings_deg"] or {}).items()},
    }


def _check_writable(obj: bpy.types.Object, motion: Motion) -> None:
    """What `write_action` would refuse, checked before anything is simulated or changed."""
    if obj.type != "ARMATURE":
        raise ValueError(f"'{obj.name}' is no longer an armature; nothing was written")
    anim = obj.animation_data
    if anim is not None and anim.use_tweak_mode:
        raise ValueError(f"armature '{obj.name}' is in NLA tweak mode; exit tweak mode before cleaning")
    missing = [name for name in motion.skeleton.names if name not in obj.pose.bones]
    if missing:
        raise ValueError(f"armature '{obj.name}' lost the bones {missing[:5]}; nothing was written")


def _read_source(obj: bpy.types.Object | None, fps: float | None) -> tuple[Motion, bpy.types.Action]:
    """(motion, source action): the source's keys, even while a result is the active action."""
    source = source_action(obj)
    anim = obj.animation_data if source is not None else None
    if source is None or anim.action == source:
        motion = read_motion(obj, fps=fps)
        return motion, obj.animation_data.action
    shown = (anim.action, anim.action_slot if action_api() == "slotted" else None)
    try:
        assign_action(obj, source)
        motion = read_motion(obj, fps=fps)
    finally:
        anim.action = shown[0]
        if shown[1] is not None:
            anim.action_slot = shown[1]
    return motion, source


def _frame_range(
    settings: FootContactSettings, scene: bpy.types.Scene, first: int, last: int
) -> tuple[int, int]:
    """The frames to simulate, (first, last) inclusive; the scene's range is cut to the action's."""
    if settings.range_mode == "ACTION":
        return first, last
    if settings.range_mode == "CUSTOM":
        return settings.frame_start, settings.frame_end
    if scene.use_preview_range:
        start, end = scene.frame_preview_start, scene.frame_preview_end
    else:
        start, end = scene.frame_start, scene.frame_end
    if end < first or start > last:
        raise ValueError(f"the scene's frames {start}-{end} miss the action's frames {first}-{last}")
    return max(start, first), min(end, last)


def _replace(obj: bpy.types.Object, previous: bpy.types.Action) -> None:
    """Drop an earlier result of the same source so the new one takes its name: the NLA tracks
    that only play it, then the action itself unless something else still uses it."""
    anim = obj.animation_data
    for track in list(anim.nla_tracks):
        if track.strips and all(strip.action == previous for strip in track.strips):
            anim.nla_tracks.remove(track)
    if previous.users == 0:
        bpy.data.actions.remove(previous)


def _to_nla(obj: bpy.types.Object, physics: bpy.types.Action) -> None:
    """Move the new result from the active action into a strip on a new NLA track that plays it."""
    anim = obj.animation_data
    slot = anim.action_slot if action_api() == "slotted" else None
    track = anim.nla_tracks.new()
    track.name = physics.name
    strip = track.strips.new(physics.name, int(physics.frame_range[0]), physics)
    if slot is not None:
        strip.action_slot = slot
    anim.action = None


class CleanRun:
    """The modal side of one clean: its job, the timer that drives it, the progress it shows."""

    def __init__(self, context: bpy.types.Context) -> None:
        self.job = start_job(context)
        self.percent = 0
        wm = context.window_manager
        self.timer = wm.event_timer_add(TICK_SECONDS, window=context.window)
        wm.progress_begin(0, 100)
        self.show_progress(context)

    def handle(self, context: bpy.types.Context, event) -> tuple[set[str], tuple[str, str] | None]:
        """React to `event`: a timer tick runs a chunk, Esc or right-click cancels. Returns the
        operator's result and an optional (level, message) report."""
        if event.type in {"ESC", "RIGHTMOUSE"} and event.value == "PRESS":
            self.end(context)
            return {"CANCELLED"}, ("WARNING", "Foot contact clean cancelled; nothing was changed")
        if event.type != "TIMER":
            return {"PASS_THROUGH"}, None
        try:
            self.job.step(TICK_SECONDS)
            if not self.job.done:
                self.show_progress(context)
                return {"RUNNING_MODAL"}, None
            message = finish_job(context, self.job)
        except Exception as err:
            self.end(context)
            _debug_traceback(err)
            return {"CANCELLED"}, ("ERROR", user_message(err))
        except BaseException:
            self.end(context)
            raise
        self.end(context)
        return {"FINISHED"}, ("INFO", message)

    def show_progress(self, context: bpy.types.Context) -> None:
        """Show the simulated share [%] on the progress bar and in the status bar."""
        done, total = self.job.frames_done()
        self.percent = round(100 * done / total)
        context.window_manager.progress_update(self.percent)
        if context.workspace is not None:
            context.workspace.status_text_set(
                f"Foot Contact: simulating frame {done} of {total} ({100 * done // total}%), Esc to cancel"
            )

    def end(self, context: bpy.types.Context) -> None:
        wm = context.window_manager
        if self.timer is not None:
            wm.event_timer_remove(self.timer)
            self.timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)


class CleanFootContact(bpy.types.Operator):
    """Simulate the active armature's action with physical foot contact and bake it as a new action
    '<action>.physics' (the original is kept); Esc cancels"""

    bl_idname = "footcontact.clean"
    bl_label = "Clean Foot Contact"
    bl_options: ClassVar[set[str]] = {"REGISTER", "UNDO"}

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self._run = CleanRun(context)
        except Exception as err:
            return _failed(self, err)
        if self._run.job.fps_warning:
            self.report({"WARNING"}, self._run.job.fps_warning)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        result, report = self._run.handle(context, event)
        if report is not None:
            self.report({report[0]}, report[1])
        if "FINISHED" in result:
            tag_redraw(context)
        return result

    def cancel(self, context: bpy.types.Context) -> None:
        self._run.end(context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            job = start_job(context)
            while not job.done:
                job.step(TICK_SECONDS)
            message = finish_job(context, job)
        except Exception as err:
            return _failed(self, err)
        if job.fps_warning:
            self.report({"WARNING"}, job.fps_warning)
        self.report({"INFO"}, message)
        return {"FINISHED"}


class AnalyzeClip(bpy.types.Operator):
    """Detect the foot contacts (with your overrides) and check the frame rate, without simulating"""

    bl_idname = "footcontact.analyze"
    bl_label = "Analyze Clip"
    bl_options: ClassVar[set[str]] = {"REGISTER", "UNDO"}

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            job = start_job(context)
        except Exception as err:
            return _failed(self, err)
        source = bpy.data.actions[job.source_name]
        store_analysis(source, job)
        feet = ", ".join(
            f"{side} down {100 * s.active.mean():.0f}% in {len(s.spans)} spans"
            for side, s in zip(FOOT_SIDES, job.cleaner.schedule.feet(), strict=True)
        )
        if job.fps_warning:
            self.report({"WARNING"}, job.fps_warning)
        flight = int(job.cleaner.schedule.flight.sum())
        self.report({"INFO"}, f"'{source.name}': {feet}, {flight} flight frames")
        tag_redraw(context)
        return {"FINISHED"}


class SwitchAction(bpy.types.Operator):
    """Switch the armature between its original action and its physics result"""

    bl_idname = "footcontact.switch_action"
    bl_label = "Switch Original / Physics"
    bl_options: ClassVar[set[str]] = {"REGISTER", "UNDO"}

    def execute(self, context: bpy.types.Context) -> set[str]:
        obj = context.active_object
        source = source_action(obj)
        if source is None:
            self.report({"ERROR"}, "Select an armature with an action")
            return {"CANCELLED"}
        anim, track = obj.animation_data, result_track(obj)
        if is_result(anim.action) or (anim.action is None and track is not None and not track.mute):
            if track is not None:
                track.mute = True
            assign_action(obj, source)
            shown = source.name
        elif track is not None and track.mute:
            track.mute = False
            anim.action = None
            shown = track.name
        else:
            result = bpy.data.actions.get(source.get(RESULT_KEY, ""))
            if result is None:
                self.report({"ERROR"}, f"'{source.name}' has no physics result; run Clean Foot Contact first")
                return {"CANCELLED"}
            assign_action(obj, result)
            shown = result.name
        self.report({"INFO"}, f"'{obj.name}' now plays '{shown}'")
        tag_redraw(context)
        return {"FINISHED"}


CLASSES = (CleanFootContact, AnalyzeClip, SwitchAction)
register, unregister = bpy.utils.register_classes_factory(CLASSES)
