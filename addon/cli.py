"""The `footcontact` console command: headless jobs with the `bpy` module, or in the Blender program
as `blender -c footcontact ...` (registered with the extension).

Exit codes: 0 done, 1 the job failed (a clear one-line message, no traceback), 2 usage error;
`clean` also 130 when interrupted by SIGINT (Ctrl-C), 143 by SIGTERM.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

from . import dependencies


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="footcontact", description=__doc__.splitlines()[0])
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show tracebacks of errors and failed files")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser(
        "demo",
        parents=[common],
        help="run the pipeline on the project's own generated clip (a walk with a pivot turn and foot skate)",
    )
    demo.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default: out/demo)")
    demo.add_argument("--fps", type=_positive, default=30.0, help="frame rate of the generated clip")
    inspect = sub.add_parser(
        "inspect",
        parents=[common],
        help="report the rig, character, clip statistics and ghost force of files",
    )
    inspect.add_argument("files", nargs="+", type=Path, help="BVH, FBX or .blend files")
    inspect.add_argument("--fps", type=_positive, help="frame rate override (the file's header may lie)")
    inspect.add_argument(
        "--mass", type=_positive, help="total mass in kg (default from the character preset)"
    )
    inspect.add_argument("--json", action="store_true", help="print one JSON document instead of text")
    _add_clean(sub, common)
    return parser


def _add_clean(sub, common: argparse.ArgumentParser) -> None:
    clean = sub.add_parser(
        "clean",
        parents=[common],
        help="simulate clips and write each as its own kind of file (BVH, FBX, .blend)",
        description="Clean BVH, FBX and .blend files on --jobs Blender worker processes, each file "
        "from a fresh scene. A BVH keeps its skeleton and channel layout; an FBX is exported with the "
        "cleaned action baked; a .blend is copied with the cleaned action beside the original. Exit "
        "codes: 0 all cleaned, 1 some failed, 2 usage error, 130 interrupted (SIGINT), 143 terminated "
        "(SIGTERM).",
    )
    clean.add_argument(
        "paths", nargs="+", type=Path, metavar="PATH", help="BVH, FBX or .blend files, or folders of them"
    )
    where = clean.add_mutually_exclusive_group()
    where.add_argument(
        "-o", "--output", type=Path, metavar="OUT", help="output file, for one input (same kind as the input)"
    )
    where.add_argument(
        "--out-dir",
        type=Path,
        metavar="DIR",
        help="folder for the outputs, named as the inputs (default: NAME.physics.EXT beside each input)",
    )
    clean.add_argument("--case", type=int, choices=(1, 2, 3, 4), default=1, help="contact case (default 1)")
    clean.add_argument(
        "--preset",
        default="default",
        metavar="NAME",
        help="character preset: a name in presets/character (default, female) or a .toml file",
    )
    clean.add_argument(
        "--simulation",
        default="default",
        metavar="NAME",
        help="simulation preset: a name in presets/simulation (default: the QP's balance terms and capture "
        "steps on; paper: the paper's objective and IPC steps; simulated_end: simulated to the last frame; "
        "osqp: the QP solved by OSQP, not DAQP) or a .toml file of the same keys (step "
        "rate, fall limits, and `qp` and `planner`: the QP and planner presets), or of only those that "
        'differ, under based_on = "default"',
    )
    clean.add_argument("--fps", type=_positive, help="frame rate override (the file's header may lie)")
    clean.add_argument("--mass", type=_positive, help="total mass in kg (default from the character preset)")
    clean.add_argument("--mu", type=_positive, help="friction coefficient (default from the case)")
    clean.add_argument(
        "--frames", type=_frame_range, metavar="A:B", help="frames to simulate, inclusive (default: all)"
    )
    clean.add_argument(
        "--no-planner",
        action="store_true",
        help="pure tracking: no balance planner (footsteps stay where the mocap put them)",
    )
    clean.add_argument(
        "--jobs", type=_count, default=1, metavar="N", help="files cleaned at once (default 1)"
    )
    clean.add_argument("--json", type=Path, dest="report", metavar="REPORT", help="write a JSON report here")
    clean.set_defaults(usage_error=clean.error)  # for what only the batch can check (exits 2)


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    # Inside Blender, Pinocchio's modules are reachable only through this (see dependencies.py).
    dependencies.add_cmeel_prefix()
    try:
        if args.command == "demo":
            from .demo import run_demo

            run_demo(args.out, fps=args.fps, log=print)
        elif args.command == "inspect":
            from .inspect_command import run_inspect

            return 1 if run_inspect(args.files, args.fps, args.mass, args.json, log=print) else 0
        elif args.command == "clean":
            return _clean(args)
    except KeyboardInterrupt:
        print(f"footcontact {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:
        if args.debug:
            traceback.print_exc()
        # RigError and PresetError are ValueErrors; Blender's operators raise RuntimeError.
        known = isinstance(err, (ValueError, OSError, RuntimeError))
        message = str(err) if known else f"internal error ({type(err).__name__}: {err}); rerun with --debug"
        print(f"footcontact {args.command}: {message}", file=sys.stderr)
        return 1
    return 0


def _clean(args: argparse.Namespace) -> int:
    from ..core.pipeline import CleanSettings
    from ..core.presets import PresetError
    from .batch import UsageError, character_preset, run_batch, simulation_preset

    try:
        _check_friction(args.mu)
        settings = CleanSettings(
            case=f"case{args.case}",
            total_mass=args.mass,
            mu=args.mu,
            fps=args.fps,
            frames=args.frames,
            character=character_preset(args.preset),
            simulation=simulation_preset(args.simulation),
            planner=not args.no_planner,
        )
        return run_batch(
            args.paths, settings, args.output, args.out_dir, args.jobs, args.report, debug=args.debug
        )
    except (UsageError, PresetError) as err:
        args.usage_error(str(err))


def _check_friction(mu: float | None) -> None:
    """`--mu` within the contact cases' own bounds (presets/cases, `friction.mu`); else UsageError."""
    from ..core.contact_cases import CASE_SCHEMA
    from .batch import UsageError

    high = CASE_SCHEMA["friction"]["mu"].high
    if mu is not None and mu > high:
        raise UsageError(f"--mu {mu:g} is out of range for a friction coefficient (0, {high:g}]")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"{text} is not a positive number")
    return value


def _count(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text} is not a whole number of at least 1")
    return int(text)


def _frame_range(text: str) -> tuple[int, int]:
    first, sep, last = text.partition(":")
    if not (sep and first.strip().lstrip("-").isdigit() and last.strip().lstrip("-").isdigit()):
        raise argparse.ArgumentTypeError(f"{text!r} is not a frame range A:B (e.g. 1:120)")
    if int(last) <= int(first):
        raise argparse.ArgumentTypeError(f"{text}: the last frame must come after the first")
    return int(first), int(last)


_command = None  # the handle of `blender -c footcontact`


def register() -> None:
    import bpy

    global _command
    _command = bpy.utils.register_cli_command("footcontact", _blender_command)


def unregister() -> None:
    import bpy

    bpy.utils.unregister_cli_command(_command)


def _blender_command(argv: list[str]) -> int:
    """`blender -c footcontact ARGS`; argparse's exit (help, usage errors) becomes the exit code."""
    try:
        return main(argv)
    except SystemExit as done:
        return done.code if isinstance(done.code, int) else 1


if __name__ == "__main__":
    sys.exit(main())
