"""`footcontact clean PATH...`: many files cleaned by N Blender worker processes in parallel.

Workers are processes because bpy is not thread-safe, the importers reset the scene, and a corrupt
file can crash Blender itself: a crashed worker costs the file it was on, and a new one takes the
rest. Each file starts from a fresh scene. This parent never imports bpy and owns every output
path: a worker writes a hidden partial file beside the output, and the parent renames it into
place once the worker has reported success, so a failed or interrupted file leaves nothing behind
and every output present is complete.

Exit codes: 0 every file cleaned, 1 some failed, 2 usage error, 130 interrupted by SIGINT (Ctrl-C),
143 by SIGTERM (files finished before the signal are kept and in the report).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import selectors
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
import uuid
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from ..core.presets import PRESETS_DIR, PresetError, preset_path
from . import dependencies

if TYPE_CHECKING:  # the core's solvers load only where needed: see `worker`
    from ..core.pipeline import CleanSettings

CLIP_SUFFIXES = (".bvh", ".fbx", ".blend")
OUTPUT_TAG = ".physics"  # default output name: NAME.physics.EXT beside the input
# What a worker prints on stdout between the lines of Blender and its importers: progress, and the
# end of a file (its result is then in the file the parent named).
PROGRESS_MARK = "footcontact-progress "
DONE_MARK = "footcontact-done "
# A worker is replaced after this many files: a long session keeps about 0.6 MB per file it cleaned.
FILES_PER_WORKER = 50
# What a file can do wrong: RigError and PresetError are ValueErrors, Blender's operators raise
# RuntimeError. Anything else is a bug and is reported with its type, numpy's LinAlgError too (a
# ValueError that says nothing to a user, as the operator's `user_message` has it).
KNOWN_ERRORS = (ValueError, OSError, RuntimeError)
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}


class UsageError(ValueError):
    """Options or paths that cannot work; the command exits 2 with this message."""


@dataclass
class Job:
    """One input file: where it goes, how far it is, and what became of it."""

    source: Path
    output: Path | None
    status: str = "pending"  # pending, running, cleaned, failed, cancelled
    reason: str | None = None
    report: dict | None = None  # the core report (`clean_file`), when cleaned
    details: str | None = None  # a traceback or the worker's last lines, shown with --debug
    seconds: float = 0.0
    fraction: float = 0.0
    stage: str = "waiting for Blender"
    token: str = field(default_factory=lambda: uuid.uuid4().hex[:12])  # names its partial files

    @property
    def partial(self) -> Path:
        """The hidden name the worker writes (the suffix last: exporters may insist on it)."""
        return self.output.with_name(f".{self.output.stem}.{self.token}.partial{self.output.suffix}")

    def fail(self, reason: str, details: str | None = None) -> None:
        self.status, self.reason, self.details = "failed", " ".join(reason.split()), details

    def entry(self) -> dict:
        return {
            "source": str(self.source),
            "output": str(self.output) if self.status == "cleaned" else None,
            "status": self.status,
            "reason": self.reason,
            "seconds": round(self.seconds, 3),
            "report": self.report,
        }


def run_batch(
    paths: list[Path],
    settings: CleanSettings,
    output: Path | None = None,
    out_dir: Path | None = None,
    parallel: int = 1,
    report_path: Path | None = None,
    debug: bool = False,
) -> int:
    """Clean every file of `paths` (folders: their clip files); returns the exit code."""
    jobs = plan(paths, output, out_dir)
    if report_path is not None and not _writable(report_path.parent):
        raise UsageError(f"cannot write the report {report_path}: its folder is missing or read-only")
    started = time.perf_counter()
    display = ProgressDisplay(sys.stderr, len(jobs), debug)
    signum = Batch(jobs, settings, parallel, display).run()
    seconds = time.perf_counter() - started
    totals = {s: sum(j.status == s for j in jobs) for s in ("cleaned", "failed", "cancelled")}
    if report_path is not None:
        report = {
            "interrupted": signal.Signals(signum).name if signum else None,
            "settings": {k: v for k, v in dataclasses.asdict(settings).items() if v is not None},
            "software": dependencies.software(),  # of this process; each file's report adds Blender's
            "files": [job.entry() for job in jobs],
            "totals": {"files": len(jobs), **totals, "seconds": round(seconds, 3)},
        }
        _write_atomically(report_path, json.dumps(report, indent=2))
    stopped = f", interrupted by {signal.Signals(signum).name}" if signum else ""
    print(
        f"{totals['cleaned']} of {len(jobs)} files cleaned, {totals['failed']} failed, "
        f"{totals['cancelled']} cancelled{stopped} ({seconds:.1f} s)"
    )
    if signum:
        return EXIT_CODES[signum]
    return 0 if totals["cleaned"] == len(jobs) else 1


def _preset_file(kind: str, name: str) -> Path:
    """presets/<kind>/<name>.toml, or the file `name` (*.toml); PresetError naming the known ones."""
    path = preset_path(kind, name)
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in (PRESETS_DIR / kind).glob("*.toml")))
        raise PresetError(f"no {kind} preset {name!r} (presets: {known}; or give a .toml file)")
    return path


def character_preset(name: str) -> dict:
    """The character preset `name` (presets/character/<name>.toml) or at path `name` (*.toml), checked."""
    path = _preset_file("character", name)
    from ..core.character import character_settings

    return character_settings(path=path)


def simulation_preset(name: str) -> str:
    """The simulation preset `name` (presets/simulation/<name>.toml) or at path `name` (*.toml),
    checked with the QP and planner presets it names; a file comes back as a full path (workers may
    start elsewhere)."""
    path = _preset_file("simulation", name)
    from ..core.footstep_planner import load_planner_settings
    from ..core.simulate import load_simulation_settings
    from ..core.tracking_qp import load_qp_settings

    settings = load_simulation_settings(path)
    load_qp_settings(settings["qp"])
    load_planner_settings(settings["planner"])
    return str(path.resolve()) if path.suffix == ".toml" else name


def plan(paths: list[Path], output: Path | None, out_dir: Path | None) -> list[Job]:
    """A job per input file. Folders give their .bvh/.fbx/.blend files, sorted, without earlier
    outputs (NAME.physics.EXT). Missing or unsupported files become failed jobs, so the rest run."""
    sources = list(_expand(paths))
    if not sources:
        raise UsageError(f"no {', '.join(CLIP_SUFFIXES)} files in {', '.join(map(str, paths))}")
    if output is not None and (len(sources) != 1 or any(p.is_dir() for p in paths)):
        raise UsageError("-o/--output takes exactly one input file; use --out-dir for several")
    jobs, claimed = [], {}
    for source in sources:
        job = Job(source, None)
        jobs.append(job)
        if not source.is_file():
            job.fail(f"{source}: file not found")
            continue
        if source.suffix.lower() not in CLIP_SUFFIXES:
            job.fail(f"{source.name}: unsupported file type (use {', '.join(CLIP_SUFFIXES)})")
            continue
        if output is not None:
            job.output = output
            if output.suffix.lower() != source.suffix.lower():
                raise UsageError(f"-o {output}: the output is written as {source.suffix}, like the input")
        elif out_dir is not None:
            job.output = out_dir / source.name
        else:
            job.output = source.with_name(f"{source.stem}{OUTPUT_TAG}{source.suffix}")
        target = job.output.resolve()
        if target == source.resolve():
            raise UsageError(f"{source}: the output would overwrite the input; choose another --out-dir")
        if target in claimed:
            raise UsageError(f"{claimed[target]} and {source} would both be written to {job.output}")
        claimed[target] = source
    return jobs


def _expand(paths: Iterable[Path]) -> Iterable[Path]:
    seen = set()
    for path in paths:
        if path.is_dir():
            inside = sorted(
                p
                for p in path.iterdir()
                if p.suffix.lower() in CLIP_SUFFIXES and not p.stem.endswith(OUTPUT_TAG) and p.is_file()
            )
        else:
            inside = [path]
        for source in inside:
            if source.resolve() not in seen:
                seen.add(source.resolve())
                yield source


class Worker:
    """A Blender process that cleans the files it is sent one at a time, each in a fresh scene (the
    importers and `open_mainfile` reset it): Blender starts once per worker, not once per file."""

    def __init__(self, selector: selectors.BaseSelector) -> None:
        self.process = subprocess.Popen(
            worker_command(),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            # Its own process group: a Ctrl-C on the terminal reaches the parent only, which then
            # stops the workers itself and removes what they were writing.
            start_new_session=True,
        )
        os.set_blocking(self.process.stdout.fileno(), False)
        selector.register(self.process.stdout, selectors.EVENT_READ, self)
        self.selector = selector
        self.job: Job | None = None
        self.files = 0
        self.closing = False
        self.log: deque[str] = deque(maxlen=20)  # its last lines, for a crash report
        self.unread = b""

    @property
    def idle(self) -> bool:
        return self.job is None and not self.closing

    def send(self, job: Job, spec: dict) -> bool:
        """Start `job`; False when the worker has died meanwhile."""
        try:
            self.process.stdin.write(json.dumps(spec).encode() + b"\n")
            self.process.stdin.flush()
        except OSError:
            return False
        self.job, self.files = job, self.files + 1
        self.log.clear()
        job.status, job.seconds = "running", time.perf_counter()
        return True

    def lines(self) -> list[str] | None:
        """The complete lines printed since the last call; None at the end of the pipe."""
        try:
            data = os.read(self.process.stdout.fileno(), 1 << 16)
        except BlockingIOError:
            return []
        if not data:
            _unregister(self.selector, self.process.stdout)
            return None
        *complete, self.unread = (self.unread + data).split(b"\n")
        return [line.decode(errors="replace").rstrip() for line in complete]

    def last_lines(self) -> list[str]:
        """Everything it printed up to its exit, which has happened. Its process group is killed
        first: nothing it left running can hold the pipe open."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.process.pid, signal.SIGKILL)
        os.set_blocking(self.process.stdout.fileno(), True)
        data, self.unread = self.unread + self.process.stdout.read(), b""
        return [line.decode(errors="replace").rstrip() for line in data.split(b"\n")]

    def close(self) -> None:
        """Let it finish: it exits once its input ends."""
        self.closing = True
        with contextlib.suppress(OSError):
            self.process.stdin.close()

    def stop(self, kill: bool) -> None:
        """End the process (at once with `kill`, else once it exits by itself) and its pipes."""
        if not kill:
            self.close()
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                kill = True
        if kill:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()
        _unregister(self.selector, self.process.stdout)
        for pipe in (self.process.stdin, self.process.stdout):
            with contextlib.suppress(OSError):
                pipe.close()


class Batch:
    """Runs the jobs on up to `parallel` workers, until done or a signal (SIGINT, SIGTERM)."""

    def __init__(
        self, jobs: list[Job], settings: CleanSettings, parallel: int, display: ProgressDisplay
    ) -> None:
        self.jobs, self.parallel, self.display = jobs, max(1, parallel), display
        self.settings = dataclasses.asdict(settings)
        self.signum: int | None = None
        self.workers: list[Worker] = []

    def run(self) -> int | None:
        """Returns the signal that stopped the batch, or None when every job finished."""
        for job in self.jobs:
            if job.status == "failed":
                self.display.finished(job)
        pending = deque(job for job in self.jobs if job.status == "pending")
        with (
            _SignalCatcher(self),
            selectors.DefaultSelector() as self.selector,
            tempfile.TemporaryDirectory(prefix="footcontact-") as results,
        ):
            self.results = Path(results)
            try:
                while (pending or any(w.job for w in self.workers)) and self.signum is None:
                    self._hand_out(pending)
                    for key, _ in self.selector.select(timeout=0.1):
                        self._read(key.data)
                    for worker in [w for w in self.workers if w.process.poll() is not None]:
                        self._retire(worker)
                    self.display.update(self.jobs)
            finally:
                for worker in self.workers:
                    worker.stop(kill=self.signum is not None or worker.job is not None)
                    if worker.job is not None:
                        _remove_partials(worker.job)  # after the kill: nothing writes them any more
                for job in self.jobs:
                    if job.status in ("pending", "running"):
                        job.status, job.reason = "cancelled", "the batch stopped before this file finished"
                self.display.close()
        return self.signum

    def _hand_out(self, pending: deque[Job]) -> None:
        while pending and self.signum is None:
            worker = next((w for w in self.workers if w.idle), None)
            if worker is None:
                if len(self.workers) >= self.parallel:
                    return
                worker = Worker(self.selector)
                self.workers.append(worker)
            job = pending.popleft()
            if not _prepare_output(job):
                self.display.finished(job)
                continue
            spec = {
                "source": str(job.source),
                "partial": str(job.partial),
                "result": str(self.results / f"{job.token}.json"),
                "token": job.token,
                "settings": self.settings,
            }
            if not worker.send(job, spec):
                pending.appendleft(job)  # the worker died idle: it is retired, the job goes elsewhere
                worker.closing = True

    def _read(self, worker: Worker, lines: list[str] | None = None) -> None:
        """Progress and end-of-file lines of the worker's job; other lines kept for crash reports."""
        for line in (worker.lines() or []) if lines is None else lines:
            job = worker.job
            if job is not None and (at := line.find(PROGRESS_MARK)) >= 0:
                fraction, _, job.stage = line[at + len(PROGRESS_MARK) :].partition(" ")
                with contextlib.suppress(ValueError):  # a line Blender itself broke into
                    job.fraction = float(fraction)
            elif job is not None and line.endswith(DONE_MARK + job.token):
                worker.job = None
                self._finish(job)
                if worker.files >= FILES_PER_WORKER:
                    worker.close()
            elif line.strip():
                worker.log.append(line)

    def _retire(self, worker: Worker) -> None:
        """A worker that exited: after its last lines, a job still on it crashed it."""
        self._read(worker, worker.last_lines())
        worker.stop(kill=False)
        self.workers.remove(worker)
        job = worker.job
        if job is not None:
            worker.job = None
            code = worker.process.returncode
            how = f"crashed ({signal.Signals(-code).name})" if code < 0 else f"exited with code {code}"
            job.fail(f"Blender {how} on this file", "\n".join(worker.log))
            self._finish(job, crashed=True)

    def _finish(self, job: Job, crashed: bool = False) -> None:
        job.seconds = time.perf_counter() - job.seconds
        if not crashed:
            try:
                result = json.loads((self.results / f"{job.token}.json").read_text())
            except (OSError, ValueError) as err:
                result = {"status": "failed", "reason": f"the worker's result is unreadable ({err})"}
            job.status, job.report = result["status"], result.get("report")
            if job.status == "failed":
                job.fail(result["reason"], result.get("traceback"))
            else:
                try:
                    job.partial.replace(job.output)
                except OSError as err:
                    job.fail(f"cannot move the output into place at {job.output} ({err.strerror})")
        _remove_partials(job)
        self.display.finished(job)

    def stop(self, signum: int, _frame) -> None:
        self.signum = signum


class _SignalCatcher:
    """SIGINT and SIGTERM stop the batch between two polls instead of raising in the middle of it.
    SIGPIPE is ignored, as Python itself does but the Blender program may not: writing to a worker
    that died must raise, not end the batch."""

    def __init__(self, batch: Batch) -> None:
        self.batch, self.previous = batch, {}

    def __enter__(self) -> _SignalCatcher:
        if threading.current_thread() is threading.main_thread():  # handlers live on the main thread
            self.previous = {s: signal.signal(s, self.batch.stop) for s in EXIT_CODES}
            self.previous[signal.SIGPIPE] = signal.signal(signal.SIGPIPE, signal.SIG_IGN)
        return self

    def __exit__(self, *_) -> None:
        for s, handler in self.previous.items():
            signal.signal(s, handler)


def _prepare_output(job: Job) -> bool:
    """The output's folder exists and takes files; else the job fails before it starts."""
    folder = job.output.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as err:
        job.fail(f"cannot write to {folder} ({err.strerror or err}); choose another --out-dir")
        return False
    return True


def _unregister(selector: selectors.BaseSelector, pipe) -> None:
    with contextlib.suppress(KeyError):
        selector.unregister(pipe)


def _remove_partials(job: Job) -> None:
    """Whatever the worker left under the partial name, exporters' own temporary names included."""
    for leftover in job.output.parent.glob(f"*{job.token}*"):
        leftover.unlink(missing_ok=True)


def _writable(folder: Path) -> bool:
    try:
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def _write_atomically(path: Path, text: str) -> None:
    partial = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.partial")
    try:
        partial.write_text(text)
        partial.replace(path)
    finally:
        partial.unlink(missing_ok=True)


class ProgressDisplay:
    """One line per finished file on `stream`; on a terminal also a bar redrawn in place."""

    def __init__(self, stream: TextIO, total: int, debug: bool = False) -> None:
        self.stream, self.total, self.debug = stream, total, debug
        self.tty, self.done = stream.isatty(), 0
        self.started = self.drawn = time.perf_counter()

    def finished(self, job: Job) -> None:
        self.done += 1
        if job.status == "cleaned":
            line = f"[{self.done}/{self.total}] {job.source} cleaned -> {job.output}: {_summary(job.report)}"
        else:
            line = f"[{self.done}/{self.total}] {job.source} failed: {job.reason}"
        self._clear()
        print(line, file=self.stream, flush=True)
        if self.debug and job.details:
            print(job.details, file=self.stream, flush=True)

    def update(self, jobs: list[Job]) -> None:
        now = time.perf_counter()
        if not self.tty or now - self.drawn < 0.1:
            return
        self.drawn = now
        running = [j for j in jobs if j.status == "running"]
        # The simulation is most of a file's time; loading and writing share the rest.
        fraction = (self.done + 0.9 * sum(j.fraction for j in running)) / self.total
        bar = "#" * round(24 * fraction)
        files = ", ".join(
            f"{j.source.name} {j.stage}" + (f" {j.fraction:.0%}" if j.stage == "simulating" else "")
            for j in running
        )
        elapsed = int(now - self.started)
        text = (
            f"[{bar:<24}] {self.done}/{self.total} {fraction:4.0%} {elapsed // 60}:{elapsed % 60:02} {files}"
        )
        width = shutil.get_terminal_size().columns - 1
        self.stream.write("\r" + text[:width] + "\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        self._clear()

    def _clear(self) -> None:
        if self.tty:
            self.stream.write("\r\x1b[K")


def _summary(r: dict) -> str:
    before, after = r["metrics"]["before"], r["metrics"]["after"]
    changes = ", ".join(
        f"{label} {before[key]:.1f} -> {after[key]:.1f} {unit}"
        for label, key, unit in (
            ("skate", "skate_mm", "mm"),
            ("penetration", "penetrate_mm", "mm"),
            ("ZMP out", "zmp_out_pct", "%"),
        )
    )
    notes = r.get("input", {}).get("notes", [])
    return (
        f"{r['frames']} frames, {r['case']}; {changes}; {len(r['resynced_frames'])} re-synced "
        f"({len(r['fall_frames'])} falls, {len(r['end_drift_frames'])} at the end), "
        f"{r['ground_support']['above_touch_pct']:.0f} % pushed from above the floor, "
        f"{r['seconds']['total']:.1f} s" + "".join(f"; note: {note}" for note in notes)
    )


def worker_command() -> list[str]:
    """The command line of a worker (see `worker`).

    Inside the Blender program a worker is that program in background mode; elsewhere it is this
    Python, which has the bpy module. Either way it imports this package under the name it has here
    (`foot_contact_physics`, or `bl_ext.<repo>.foot_contact_physics` for the installed extension,
    which Blender makes importable at startup, --factory-startup included).
    """
    code = f"import importlib, sys, bpy; sys.exit(importlib.import_module({__name__!r}).worker())"
    bpy = sys.modules.get("bpy")
    blender = bpy.app.binary_path if bpy is not None else ""
    if blender:
        return [blender, "-b", "--factory-startup", "--python-expr", code]
    return [sys.executable, "-c", code]


def worker() -> int:
    """A worker's loop: one JSON spec a line on stdin (source, partial, result, token, settings);
    for each, clean the source into its partial name, write the outcome to `result` and print the
    done line. Ends when stdin does."""
    dependencies.add_cmeel_prefix()
    for line in sys.stdin:
        spec = json.loads(line)
        _write_atomically(Path(spec["result"]), json.dumps(clean_one(spec)))
        print(f"{DONE_MARK}{spec['token']}", flush=True)
    return 0


def clean_one(spec: dict) -> dict:
    """The outcome of one spec: {"status": "cleaned", "report"} or {"status": "failed", "reason",
    "traceback"}; never raises for what the file or the settings do wrong."""
    try:
        from ..core.pipeline import CleanSettings
        from .clean_command import clean_file

        settings = dict(spec["settings"])
        if settings.get("frames") is not None:
            settings["frames"] = tuple(settings["frames"])
        report = clean_file(Path(spec["source"]), Path(spec["partial"]), CleanSettings(**settings), _progress)
        return {"status": "cleaned", "report": report}
    except Exception as err:
        reason = str(err)
        if not isinstance(err, KNOWN_ERRORS) or isinstance(err, np.linalg.LinAlgError):
            reason = f"internal error ({type(err).__name__}: {err}); rerun with --debug for the traceback"
        return {"status": "failed", "reason": reason, "traceback": traceback.format_exc()}


def _progress(fraction: float, stage: str) -> None:
    print(f"{PROGRESS_MARK}{fraction:.3f} {stage}", flush=True)
