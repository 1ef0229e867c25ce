"""``jaxdem animate DIR`` (an animation of a run's trajectory) and ``jaxdem verify``
(the analytic validation cases, their figures and a pass/fail table)."""

from __future__ import annotations

import sys
from pathlib import Path

from jaxdem.cli.common import err


def cmd_animate(args) -> int:
    from jaxdem.output.animate import animate

    d = Path(args.dir)
    if not d.is_dir():
        err(f"animate: {d} is not a directory (give the --out DIR of a run made with --trajectory xyz|vtk)")
        return 2
    try:
        path = animate(d, args.output, fmt=args.format, color=args.color, fps=args.fps, max_frames=args.max_frames,
                       log=lambda m: print(f"jaxdem: {m}", file=sys.stderr))
    except (FileNotFoundError, ValueError, RuntimeError) as e:
        err(f"animate: {e}")
        return 2
    print(f"jaxdem: animation written: {path}")
    return 0


def cmd_verify(args) -> int:
    from jaxdem.verify import table, verify

    cases = [c.strip() for c in args.cases.split(",") if c.strip()] if args.cases else None
    try:
        body = verify(args.out, cases=cases, configs=args.configs, log=lambda m: print(f"jaxdem: {m}", file=sys.stderr))
    except (FileNotFoundError, ValueError) as e:
        err(f"verify: {e}")
        return 2
    print(table(body))
    print(f"jaxdem: verify: table in {Path(args.out) / 'verify.json'}, figures in {args.out}/")
    return 0 if body["passed"] else 1


def add_parsers(sub):
    from jaxdem.verify import CASES

    a = sub.add_parser("animate", help="render a run's trajectory (top and side view) to mp4 or gif",
                       description="Render the trajectory a run wrote (jaxdem run CONFIG --trajectory xyz|vtk --out DIR): "
                       "a top view and a side view, walls at their phase, grains coloured by speed or species.")
    a.add_argument("dir", metavar="DIR", help="the run's output directory (with traj.xyz or traj.pvd, and walls.pvd)")
    a.add_argument("--output", "-o", default=None, metavar="FILE", help="output file (default DIR/animation.mp4 or .gif)")
    a.add_argument("--format", choices=("auto", "mp4", "gif"), default="auto",
                   help="auto (default): mp4 through imageio-ffmpeg's ffmpeg, gif when there is none")
    a.add_argument("--color", choices=("speed", "species"), default="speed",
                   help="colour grains by speed relative to the channel (default) or by material")
    a.add_argument("--fps", type=int, default=10, help="frames per second (default 10)")
    a.add_argument("--max-frames", type=int, default=None, metavar="K", help="only the first K frames")
    a.set_defaults(func=cmd_animate)

    v = sub.add_parser("verify", help="run the analytic validation cases (thesis Ch. 4): figures and a pass/fail table",
                       description="Run the validation scenes of configs/validation against their analytic answers; "
                       "write DIR/verify.json and figures in the form of the thesis's Figs. 4.1-4.6.  Exit code 1 if a "
                       "check fails.")
    v.add_argument("--out", "-o", default="runs/verify", metavar="DIR", help="output directory (default runs/verify)")
    v.add_argument("--cases", default=None, metavar="A,B",
                   help=f"only these cases (default all): {', '.join(CASES)}")
    v.add_argument("--configs", default=None, metavar="DIR",
                   help="the validation scene files (default: the repository's configs/validation)")
    v.set_defaults(func=cmd_verify)
