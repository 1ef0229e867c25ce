"""``jaxdem design``: the design of a mixture scene that maximises its species' flow contrast."""

from __future__ import annotations

import sys

from jaxdem.cli.common import err, guarded, read_scene, study_output

#: what a search carries on from (jaxdem.studies.design.command)
CHECKPOINTS = ("design_state.json",)


def cmd_design(args) -> int:
    from jaxdem.scene import ConfigError, apply_overrides

    try:
        cfg = apply_overrides(read_scene(args.config), args.set)
        from jaxdem.scene.channel import resolve
        from jaxdem.studies.design import settings

        resolve({k: v for k, v in cfg.items() if k != "design"})  # invalid input stops here
        settings.read(cfg)
    except (ConfigError, OSError) as e:
        err(e)
        return 2
    try:
        out_dir, again = study_output(args, "design", CHECKPOINTS)
    except ConfigError as e:
        err(e)
        return 2
    res = {}

    def job():
        from jaxdem.studies.design.command import run_design

        res.update(run_design(cfg, out_dir, resume=args.resume, progress=not args.no_progress,
                              log=lambda m: print(f"jaxdem: {m}", file=sys.stderr)))

    code = guarded(job, out_dir, again, checkpoints=CHECKPOINTS)
    if code:
        return code
    b = res["best"]
    where = ", ".join(f"{k} = {v:.4g}" for k, v in b["design"].items())
    print(f"jaxdem: best design {where}: {res['objective']} = {b['value']:.4g} +- {b['sd']:.2g} (surrogate), "
          f"after {len(res['evaluations'])} designs and simulated time {res['simulated_time']:.0f}; outputs in {out_dir}/")
    return 0


def add_parser(sub, overrides):
    c = sub.add_parser("design", help="search the chamber and drive that separate a mixture best",
                       description="Maximise a mixture scene's separation over the [design] variables within a budget "
                       "of simulated time (Bayesian optimisation; configs/README.md): the flow contrast R_net(a) - R_net(b) "
                       "at the design's frequency (design.objective = 'contrast'), or the window nu_c(a) - nu_c(b) "
                       "('window'); writes DIR/design.json and design.png. --resume carries on, with a larger "
                       "design.budget if given.")
    c.add_argument("config", metavar="CONFIG", help="channel scene file (.toml) of a mixture with a [design] section")
    c.add_argument("--out", "-o", default=None, metavar="DIR", help="output directory (default: runs/<file name>_design)")
    c.add_argument("--resume", action="store_true", help="carry on from DIR/design_state.json after a stop")
    c.add_argument("--overwrite", action="store_true",
                   help="replace the search already in DIR (without it, a DIR that holds one is refused)")
    c.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    overrides(c)
    c.set_defaults(func=cmd_design)
