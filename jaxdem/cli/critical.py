"""``jaxdem critical``: the critical frequency nu_c of a channel scene file."""

from __future__ import annotations

import sys

from jaxdem.cli.common import err, guarded, read_scene, study_output

#: what a search carries on from (jaxdem.studies.critical.search)
CHECKPOINTS = ("critical_state.json",)
#: command-line options that set [critical] keys
OPTIONS = ("tol_hz", "strategy", "walkers", "workers", "mode", "max_time", "window", "warm", "observable")


def cmd_critical(args) -> int:
    from jaxdem.scene import ConfigError, apply_overrides

    try:
        cfg = apply_overrides(read_scene(args.config), args.set)
        from jaxdem.scene.channel import resolve
        from jaxdem.studies.critical import settings

        resolve(cfg)  # invalid input stops here, before any process starts
        kw = {k: getattr(args, k) for k in OPTIONS if getattr(args, k, None) is not None}
        settings.read(cfg, kw)
    except (ConfigError, OSError) as e:
        err(e)
        return 2
    try:
        out_dir, again = study_output(args, "critical", CHECKPOINTS)
    except ConfigError as e:
        err(e)
        return 2
    res = {}

    def job():
        from jaxdem.studies.critical import find

        res.update(find(cfg, out_dir, resume=args.resume, progress=not args.no_progress,
                        log=lambda m: print(f"jaxdem: {m}", file=sys.stderr), **kw))

    code = guarded(job, out_dir, again, checkpoints=CHECKPOINTS)
    if code:
        return code
    if res.get("nu_c_hz") is None:
        print(f"jaxdem: critical: no interval yet ({res['status']}); outputs in {out_dir}/")
        return 0
    lo, hi = res["interval_hz"]
    word = "converged" if res["converged"] else f"NOT converged ({res['status']})"
    print(f"jaxdem: critical frequency nu_c = {res['nu_c_hz']:.3f} Hz, {100 * res['level']:.0f} % interval "
          f"[{lo if lo is not None else float('-inf'):.3f}, {hi if hi is not None else float('inf'):.3f}] Hz, {word}; "
          f"simulated time {res['simulated_time']:.0f} (x {res['N']} grains), wall {res['wall_time_s']:.0f} s; "
          f"outputs in {out_dir}/")
    return 0


def add_parser(sub, overrides):
    c = sub.add_parser("critical", help="find the critical frequency, where the net flow changes sign",
                       description="Find nu_c of a channel scene file: a safeguarded stochastic secant on R̂ = 2<v_x>/H "
                       "with walkers that keep running ([critical] section, configs/README.md); writes DIR/critical.json "
                       "and critical.png.")
    c.add_argument("config", metavar="CONFIG", help="channel scene file (.toml), with or without a [critical] section")
    c.add_argument("--out", "-o", default=None, metavar="DIR", help="output directory (default: runs/<file name>_critical)")
    c.add_argument("--resume", action="store_true", help="carry on from DIR's checkpoint after a kill")
    c.add_argument("--overwrite", action="store_true",
                   help="replace the search already in DIR (without it, a DIR that holds a run is refused)")
    c.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    c.add_argument("--tol", dest="tol_hz", type=float, default=None, metavar="HZ", help="critical.tol_hz (default 0.1)")
    c.add_argument("--strategy", choices=("adaptive", "grid"), default=None, help="critical.strategy")
    c.add_argument("--walkers", type=int, default=None, metavar="K", help="critical.walkers")
    c.add_argument("--workers", type=int, default=None, metavar="K", help="critical.workers (worker processes)")
    c.add_argument("--mode", choices=("auto", "serial", "batch", "workers"), default=None, help="critical.mode")
    c.add_argument("--max-time", dest="max_time", type=float, default=None, metavar="T", help="critical.max_time")
    c.add_argument("--window", type=float, default=None, metavar="T", help="critical.window")
    c.add_argument("--warm", type=float, default=None, metavar="T", help="critical.warm")
    c.add_argument("--observable", choices=("rhat", "counts"), default=None, help="critical.observable")
    overrides(c)
    c.set_defaults(func=cmd_critical)
