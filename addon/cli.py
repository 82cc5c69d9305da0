"""The `footcontact` console command: headless jobs with the `bpy` module.

Exit codes: 0 done, 1 the job failed (a clear one-line message, no traceback), 2 usage error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="footcontact", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser(
        "demo",
        help="run the pipeline on the project's own generated clip (a walk with a pivot turn and foot skate)",
    )
    demo.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default: out/demo)")
    demo.add_argument("--fps", type=float, default=30.0, help="frame rate of the generated clip")
    inspect = sub.add_parser(
        "inspect", help="report the rig, character, clip statistics and ghost force of files"
    )
    inspect.add_argument("files", nargs="+", type=Path, help="BVH, FBX or .blend files")
    inspect.add_argument("--fps", type=float, help="frame rate override (the file's header may lie)")
    inspect.add_argument("--mass", type=float, help="total mass in kg (default from the character preset)")
    inspect.add_argument("--json", action="store_true", help="print one JSON document instead of text")
    clean = sub.add_parser("clean", help="simulate a clip and write it as BVH with the input's skeleton")
    clean.add_argument("source", type=Path, help="BVH, FBX or .blend file")
    clean.add_argument("-o", "--output", type=Path, required=True, help="cleaned BVH to write")
    clean.add_argument("--case", type=int, choices=(1, 2, 3, 4), default=1, help="contact case (default 1)")
    clean.add_argument("--fps", type=float, help="frame rate override (the file's header may lie)")
    clean.add_argument("--mass", type=float, help="total mass in kg (default from the character preset)")
    clean.add_argument("--mu", type=float, help="friction coefficient (default from the case)")
    clean.add_argument("--json", type=Path, dest="report", help="write the report as JSON here")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "demo":
            from .demo import run_demo

            run_demo(args.out, fps=args.fps, log=print)
        elif args.command == "inspect":
            from .inspect_command import run_inspect

            return 1 if run_inspect(args.files, args.fps, args.mass, args.json, log=print) else 0
        elif args.command == "clean":
            from ..core.pipeline import CleanSettings
            from .clean_command import run_clean

            settings = CleanSettings(case=f"case{args.case}", total_mass=args.mass, mu=args.mu, fps=args.fps)
            return run_clean(args.source, args.output, settings, args.report)
    except (ValueError, OSError, RuntimeError) as err:
        print(f"footcontact {args.command}: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
