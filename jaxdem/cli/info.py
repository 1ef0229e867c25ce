"""``jaxdem validate`` (every check, no run) and ``jaxdem keys`` (the key reference)."""

from __future__ import annotations

from jaxdem.cli.common import err, load_general, read_file, resolve_channel, warn


def _caught(strict, job):
    """``job()`` with its ConfigWarnings printed once each (errors with --strict)."""
    import warnings

    from jaxdem.scene import ConfigError, ConfigWarning

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always", ConfigWarning)
        out = job()
    said = []
    for w in seen:
        msg = str(w.message)
        if issubclass(w.category, ConfigWarning) and msg not in said:
            if strict:
                raise ConfigError(msg + " (strict mode)")
            said.append(msg)
            warn(msg)
    return out


def check_channel_file(cfg, strict=False):
    """Every check a command makes on a channel scene file (parsed TOML, overrides
    applied) before it computes anything, by the commands' own functions:

    * the scene (:func:`jaxdem.scene.channel.resolve`: [scene], [channel], [[species]],
      [contact], [guard], [run], with the drive period against scene.dt) and the
      time-step check ``jaxdem run`` makes, on the scene's own grains, every species
      present (:func:`jaxdem.scene.build.check_time_step`);
    * with [sweep]: every grid point, as ``jaxdem sweep`` checks it
      (:func:`jaxdem.studies.sweep.points.checked_points`, the time-step check included);
    * with [critical]: its settings and their sense against the scene, as ``jaxdem
      critical`` checks them (:mod:`jaxdem.studies.critical.settings`);
    * with [design]: its settings, and every corner of its box as a scene with the
      time-step check, as ``jaxdem design`` checks them (:mod:`jaxdem.studies.design.settings`).

    Returns a dict for the report; raises ConfigError / TimeStepError."""
    from jaxdem.scene.build import build, check_time_step
    from jaxdem.studies.critical import settings
    from jaxdem.studies.sweep.points import checked_points

    out = {}
    if "sweep" in cfg:  # the points are what runs (a point may set what the base leaves out)
        _, axes, points, cfgs = _caught(strict, lambda: checked_points(cfg))
        rcfg = cfgs[0]
        out["sweep"] = (axes, len(points))
    else:
        rcfg = resolve_channel(cfg, strict)
    built = build(rcfg)
    out["dt"] = check_time_step(rcfg, built)
    if "critical" in cfg:
        from jaxdem.scene.channel import frames_unused

        c = settings.read(cfg)
        settings.check_scene(c, rcfg)
        for w in frames_unused(rcfg, "a critical-frequency search"):
            if strict:
                from jaxdem.scene import ConfigError

                raise ConfigError(w + " (strict mode)")
            warn(w)
        out["critical"] = c
    if "design" in cfg:
        from jaxdem.studies.design import settings as design_settings

        d = design_settings.read(cfg)
        design_settings.check_box(d, cfg)
        out["design"] = d
    out.update(rcfg=rcfg, built=built)
    return out


def _validate_channel(args, cfg, src) -> int:
    from jaxdem.engine.timestep import TimeStepError
    from jaxdem.scene import ConfigError

    try:
        res = check_channel_file(cfg, args.strict)
    except (ConfigError, TimeStepError) as e:
        err(e)
        return 2
    rcfg, (spec, _, channel, N, nu) = res["rcfg"], res["built"]
    msg = "dt check off (guard.check_dt = false)"
    if res["dt"] is not None:
        tc, steps = res["dt"]
        msg = f"t_c = {tc:.4g}: {steps:.1f} steps per contact (every pair of grain kinds), OK"
    ch = rcfg["channel"]
    lines = [f"{src}: OK (channel scene file, run by jaxdem.studies.sorter)",
             f"  channel      {channel.name}: N = {N} (eta = {ch['eta_resolved']:.3g}), H = {channel.H:.4g}, "
             f"U = {channel.U:.4g}, L = {channel.L:.4g}, nu = {nu:.4g} ({ch['frequency_hz_resolved']:.4g} Hz), "
             f"A = {ch['A']:g}, {len(spec.walls)} wall(s) ({spec.wall_model}"
             f"{'; side walls as planes past the ends' if ch.get('side_walls') == 'planes' else ''})",
             f"  contact      {msg}"]
    if "sweep" in res:
        axes, n = res["sweep"]
        lines[1] = lines[1].replace("  channel    ", "  channel (point 0)", 1)
        lines.append(f"  sweep        {n} point(s) over {', '.join(f'{k} ({len(v)})' for k, v in axes.items())}: "
                     "every point resolves and passes the dt check")
    if "critical" in res:
        c = res["critical"]
        lo, hi = c["bracket_hz"]
        lines.append(f"  critical     bracket [{lo:g}, {hi:g}] Hz, tol {c['tol_hz']:g} Hz, {c['strategy']}"
                     + (f", species {c['species']}" if c["species"] else ""))
    if "design" in res:
        d = res["design"]
        lines.append(f"  design       {len(d['variables'])} variable(s) ({', '.join(n for n, _, _ in d['variables'])}), "
                     + (f"window nu_c({d['species'][0]}) - nu_c({d['species'][1]}), one critical search a design"
                        if d["objective"] == "window" else
                        f"contrast {d['species'][0]} - {d['species'][1]}, {d['seeds']} seeds")
                     + f", budget {d['budget']:g}: "
                     "every corner of the box resolves and passes the dt check")
    print("\n".join(lines))
    return 0


def cmd_validate(args) -> int:
    from jaxdem.engine.timestep import TimeStepError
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
        f"  laws         normal={spec.normal} damping={spec.damping} tangential={spec.tangential} "
        f"walls={spec.wall_model}",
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
