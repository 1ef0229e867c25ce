"""``jaxdem validate`` (every check, no run) and ``jaxdem keys`` (the key reference)."""

from __future__ import annotations

from jaxdem.cli.common import err, load_general, read_file, resolve_channel


def _validate_channel(args, cfg, src) -> int:
    import numpy as np

    from jaxdem import make_state
    from jaxdem.engine.run import TimeStepError, check_dt
    from jaxdem.scene import ConfigError
    from jaxdem.scene.build import build

    try:
        rcfg = resolve_channel(cfg, args.strict)
        spec, params, channel, N, nu = build(rcfg)
        gd = rcfg["guard"]
        msg = "dt check off (guard.check_dt = false)"
        if gd["check_dt"]:
            st = make_state(spec, np.zeros((N, 3)))  # the check needs masses and radii, not positions
            tc, steps = check_dt(spec, params, st, v_impact=gd["impact_velocity"], min_steps=gd["min_steps_per_contact"])
            msg = f"t_c = {tc:.4g}: {steps:.1f} steps per contact"
    except (ConfigError, TimeStepError) as e:
        err(e)
        return 2
    ch = rcfg["channel"]
    print(f"{src}: OK (channel scene file, run by jaxdem.studies.sorter)\n"
          f"  channel      {channel.name}: N = {N} (eta = {ch['eta_resolved']:.3g}), H = {channel.H:.4g}, "
          f"U = {channel.U:.4g}, L = {channel.L:.4g}, nu = {nu:.4g} ({ch['frequency_hz_resolved']:.4g} Hz), "
          f"A = {ch['A']:g}, {len(spec.walls)} wall(s)\n"
          f"  contact      {msg}")
    return 0


def cmd_validate(args) -> int:
    from jaxdem.engine.run import TimeStepError
    from jaxdem.scene import ConfigError

    try:
        cfg, src = read_file(args)
        if "channel" in cfg:
            return _validate_channel(args, cfg, src)
        scene = load_general(src, args.set, args.strict)
    except (ConfigError, TimeStepError) as e:
        err(e)
        return 2
    spec = scene.spec
    tc, v = scene.contact_time()
    g = scene.config["guard"]
    lines = [
        f"{src}: OK",
        f"  scene        {scene.name}: {spec.n} grain(s), {len(spec.walls)} wall(s), {spec.n_materials} material(s), "
        f"{spec.dtype}",
        f"  laws         normal={spec.normal} damping={spec.damping} tangential={spec.tangential}",
        f"  neighbours   {spec.resolved_neighbor}",
        f"  time         dt = {scene.dt:g}, {scene.n_steps} steps, duration {scene.duration:g} "
        f"({scene.duration * scene.time_unit_s:.4g} s at {scene.time_unit_s:g} s per time unit)",
        f"  contact      t_c = {tc:.4g} at v = {v:.3g}: {tc / scene.dt:.1f} steps per contact"
        + ("" if g["check_dt"] else " (dt check off: guard.check_dt = false)"),
        f"  output       every {scene.record_every} steps ({scene.n_steps // scene.record_every} records) "
        f"of {', '.join(scene.observables)}; trajectory: {scene.outputs['trajectory'] or 'none'}",
    ]
    print("\n".join(lines))
    return 0


def cmd_keys(args) -> int:
    from jaxdem.scene import key_reference

    print(key_reference())
    return 0
