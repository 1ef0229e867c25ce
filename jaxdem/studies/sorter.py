"""The channel job: resolve, build, pour, run with exits in checkpointed chunks, measure.

:func:`run_sorter` is what ``jaxdem run`` does with a channel scene file.  It writes
``flow.csv`` (flushed after every chunk), ``checkpoint.npz`` (the state and the records,
replaced atomically after every chunk), and at the end ``summary.json``, ``flow.png`` and
``state.npz`` (the final state).  ``summary.json`` is written on Ctrl-C or a crash too, so
nothing computed is lost; ``resume=True`` carries on from the checkpoint and gives, bit
for bit, the numbers of a run that was never stopped; ``from_dir`` starts a new run from
another run's final state (one pour, many frequencies).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from jaxdem.engine.kernels.build import kernel_parts
from jaxdem.output.io import versions
from jaxdem.output.runlog import RunLog
from jaxdem.scene.build import build, channel_state, check_time_step, grain_arrays, mixture
from jaxdem.scene.defaults import without_execution_keys
from jaxdem.scene.pour import start
from jaxdem.scene.reader import ConfigError
from jaxdem.studies.fingerprint import check_from, scene_fingerprint
from jaxdem.studies.sorter_outputs import (
    SPECIES_OBSERVABLES,
    append_flow_csv,
    plot_flow,
    plot_segregation,
    segregation_summary,
    start_flow_csv,
    summarise,
    thermo_line,
)

OBSERVABLES = ("t", "flow", "n_active", "mean_vx", "pos", "active")


def _fingerprint(cfg):
    """What a checkpoint must share with the run that resumes it: the physics and the
    schedule, not the progress bar or the trajectory files."""
    body = {k: v for k, v in without_execution_keys(cfg).items() if k != "warnings"}
    body["run"] = {k: v for k, v in body["run"].items()
                   if k not in ("progress", "trajectory", "trajectory_interval", "segregation_window")}
    return json.dumps(body, sort_keys=True, default=str)


def _slack_path(cfg):
    """Where the list slack this scene ended with is kept (JAXDEM_CACHE_DIR): keyed by
    the physics and the start, not by the schedule or the name."""
    from jaxdem.engine.cache import cache_dir
    from jaxdem.version import __version__

    body = {k: v for k, v in cfg.items() if k not in ("warnings", "run", "guard")}
    body["scene"] = {k: v for k, v in body["scene"].items() if k not in ("name", "duration", "n_steps")}
    body["version"] = __version__
    key = hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()[:20]
    return cache_dir() / f"lists_{key}.json"


def known_slack(cfg) -> int:
    """The neighbour-list slack (``extra_capacity``) an earlier run of this scene ended
    with, 0 if none is known.  A rerun allocates it from the start: it then needs no
    reallocation, so no second compile of the chunk and no rerun of the chunk that
    overflowed.  The numbers do not depend on it (the half list is sorted, so the force
    sums keep their order whatever the capacities): a 40-unit run at 10 Hz that
    reallocated and a rerun that started with its slack wrote byte-identical flow.csv
    files (experiments/bench/README.md, start-up).  Overflow is still checked after every
    chunk."""
    try:
        v = json.loads(_slack_path(cfg).read_text())["extra_capacity"]
        return v if isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 4096 else 0
    except (OSError, ValueError, KeyError, TypeError):
        return 0


def remember_slack(cfg, extra: int):
    """Keep ``extra`` for the next run of this scene, unless a larger slack is already
    kept (the slack only grows: a scene that needed it once may again); atomically, and
    never fails the run."""
    if int(extra) <= known_slack(cfg):
        return
    path = _slack_path(cfg)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"extra_capacity": int(extra)}))
        os.replace(tmp, path)
    except OSError:
        pass


def modelling_choices(cfg, channel):
    """The modelling choices that move the flows by more than their error bars (the
    attraction clamp, the wall model, the lid, the side walls and shoulders, the insertion
    block and its frame), as in force."""
    ex = channel.exits
    return {
        "clamp_normal": cfg["contact"]["clamp_normal"], "onset": cfg["contact"]["onset"],
        "wall_model": cfg["contact"]["wall_model"], "wall_lever": cfg["contact"].get("wall_lever", "contact"),
        "lid": cfg["channel"]["lid"],
        "side_walls": cfg["channel"].get("side_walls", "finite"), "shoulders": bool(cfg["channel"].get("shoulders", False)),
        "wall_height": cfg["channel"]["wall_height"], "frame": cfg["scene"]["frame"],
        "insertion_block": {"lo": list(ex.insert_lo), "hi": list(ex.insert_hi), "frame": "lab",
                            "velocity": "at rest in the lab frame",
                            # scene.check_every = k > 1: a waiting grain waits for the next k-th step
                            "every_steps": cfg["scene"].get("check_every", 1)},
    }


def _load_from(from_dir, cfg, channel, N, log, any_scene=False):
    """The final state of the run in ``from_dir``, checked against this scene (its
    fingerprint, N) before anything is written or compiled: (the state.npz arrays, path)."""
    src = Path(from_dir) / "state.npz"
    if not src.exists():
        raise ConfigError(f"--from {from_dir}: no state.npz there (a completed channel run writes it); "
                          "give the output directory of a finished run")
    try:
        d = np.load(src)
        saved = str(d["scene"][()]) if "scene" in d.files else None
    except (OSError, ValueError) as e:
        raise ConfigError(f"--from {from_dir}: its state.npz cannot be read ({e}); give the output directory of a "
                          "finished run") from None
    check_from(saved, cfg, channel, from_dir, any_scene, log)
    if d["pos"].shape[0] != N:
        raise ConfigError(f"--from {from_dir}: its state has {d['pos'].shape[0]} grains but this scene has "
                          f"channel.N = {N}; use the same N")
    return d, src


def _start_state(spec, params, channel, N, cfg, from_dir, log, any_scene=False, loaded=None):
    seed = int(cfg["scene"]["seed"])
    if from_dir is None:
        return channel_state(cfg, spec, **start(cfg, spec, params, channel, N, log=log), seed=seed), None
    d, src = loaded or _load_from(from_dir, cfg, channel, N, log, any_scene)
    log(f"from: starting at the final state of {src} (t = {float(d['t']):g} there; this run starts at t = 0)")
    st = channel_state(cfg, spec, d["pos"], vel=d["vel"], omega=d["omega"], active=d["active"].astype(bool),
                       q=d["q"] if "q" in d.files else None, seed=seed)
    return st, str(src)


def _trajectory(out, ru, spec, params, channel, st, meta):
    """The trajectory writer (None for run.trajectory = "none") and its frame spacing in
    records; a fresh run writes its first frame, at the start state."""
    if ru["trajectory"] == "none":
        return None, 0
    from jaxdem.output.trajectory import TrajectoryWriter

    static: dict[str, Any] = {"radius": np.asarray(st.radius), "mass": np.asarray(st.mass),
                              "material": np.asarray(st.material)}
    if st.bodies is not None:
        from jaxdem.output.clump_frames import body_static

        static["bodies"] = body_static(st.bodies, st.radius, st.material)
    tw = TrajectoryWriter(out, ru["trajectory"], spec, params, static, channel.domain_lo, channel.domain_hi,
                          resume=(meta or {}).get("trajectory"))
    if not tw.times:
        tw.write(st.t, st.pos, st.vel, st.omega, st.active, q=None if st.bodies is None else st.bodies.q)
    return tw, max(1, int(round(ru["trajectory_interval"] / ru["record_interval"])))


def _write_frames(tw, rec, first, k):
    """The chunk's records whose global index (from 1) is a multiple of k, as frames."""
    for j in range(len(rec["t"])):
        if (first + j + 1) % k == 0:
            tw.write(rec["t"][j], rec["pos"][j], rec["vel"][j], rec["omega"][j], rec["active"][j],
                     q=rec["q"][j] if "q" in rec else None)


class _CompileClock:
    """The seconds jax spends tracing, lowering and compiling (jax.monitoring's compile
    events), summed while it is on."""

    EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
              "/jax/core/compile/backend_compile_duration")

    def __init__(self):
        self.total = 0.0

    def _hear(self, event, duration_secs, **_):
        if event in self.EVENTS:
            self.total += float(duration_secs)

    def __enter__(self):
        import jax.monitoring

        jax.monitoring.register_event_duration_secs_listener(self._hear)
        return self

    def __exit__(self, *exc):
        import jax.monitoring

        off = getattr(jax.monitoring, "unregister_event_duration_listener", None)
        if off is not None:
            off(self._hear)
        return False


def run_sorter(cfg: dict, out_dir=None, log=print, *, resume=False, from_dir=None, from_any_scene=False):
    """Run a channel scene file (parsed TOML) and write its outputs; returns the summary.

    ``resume``: carry on from ``out_dir/checkpoint.npz`` (the same file and overrides).
    ``from_dir``: start from ``from_dir/state.npz`` (another run's final state) instead
    of pouring; the drive may differ, the geometry, N and the grain sizes may not, and
    the rest of the scene only with ``from_any_scene`` (:func:`check_from`).  Every
    message goes to ``log`` and to ``out_dir/log.txt`` (appended to on ``resume``)."""
    t_call = time.perf_counter()
    log = RunLog(log)
    with _CompileClock() as clock, log.warnings():
        try:
            return _run_sorter(cfg, out_dir, log, resume, from_dir, from_any_scene, t_call, clock)
        except ValueError as e:  # a ConfigError or TimeStepError: the command prints it, log.txt keeps it
            log.note(f"error: {e}")
            raise


def _run_sorter(cfg, out_dir, log, resume, from_dir, from_any_scene, t_call, clock):
    from jaxdem.engine import run as rn
    from jaxdem.engine import step as stp
    from jaxdem.engine.clump_step import grain_view
    from jaxdem.engine.energy import thermo
    from jaxdem.output import checkpoint as ckpt
    from jaxdem.output.progress import Progress
    from jaxdem.scene.channel import resolve

    rcfg = resolve(cfg)
    for w in rcfg["warnings"]:
        log.warning(w)
    spec, params, channel, N, nu = build(rcfg)
    sc, ru, gd = rcfg["scene"], rcfg["run"], rcfg["guard"]
    loaded = _load_from(from_dir, rcfg, channel, N, log, from_any_scene) if from_dir is not None else None
    out = Path(out_dir or "out")
    out.mkdir(parents=True, exist_ok=True)
    log.open(out, append=resume, what=f"{'resume of ' if resume else ''}channel run {sc['name']} in {out}/")
    dt = float(params.dt)
    n_steps = int(round(sc["duration"] / dt))
    every = max(1, int(round(ru["record_interval"] / dt)))
    n_steps = (n_steps // every) * every
    chunk = max(every, int(round(ru["chunk_time"] / dt)) // every * every)
    ck_path = out / "checkpoint.npz"
    fp = _fingerprint(rcfg)
    check_time_step(rcfg, (spec, params, channel, N, nu))  # before the pour: what `jaxdem validate` checks
    t_pour = time.perf_counter()
    st, from_src = _start_state(spec, params, channel, N, rcfg, from_dir, log, from_any_scene, loaded)
    pour_time = time.perf_counter() - t_pour
    if spec.check_every == "auto":  # once for the run (each chunk's simulate would compile its own k)
        spec = spec.replace(check_every=rn.resolve_check_every(spec, params, st, every, gd["impact_velocity"]))
        log(f"check_every auto: rebuild check and insertion every {spec.check_every} steps")
    if gd["check_dt"]:
        tc, steps = rn.check_dt(spec, params, st, v_impact=gd["impact_velocity"], min_steps=gd["min_steps_per_contact"])
        log(f"dt check: t_c = {tc:.4g} at the fastest expected impact, {steps:.0f} steps per contact")
    rows, done, n_realloc, n_reruns, meta = [], 0, 0, 0, None
    extra = slack0 = known_slack(rcfg)
    st = stp.prepare(spec, params, st, extra_capacity=extra)
    if resume:
        if not ck_path.exists():
            raise ConfigError(f"--resume: no checkpoint in {out}/ (a run writes checkpoint.npz after every chunk "
                              "and removes it when it completes); drop --resume to start afresh")
        try:
            st, rows, meta = ckpt.load(ck_path, st, fingerprint=fp)
        except ckpt.CheckpointError as e:
            raise ConfigError(f"--resume: {e} (rerun with the same file and --set options, or use another --out)") from None
        done, extra, n_realloc = int(meta["steps"]), int(meta["extra_capacity"]), int(meta["reallocations"])
        from_src = meta.get("from")
        log(f"resume: carrying on at step {done} of {n_steps} (t = {done * dt:g})")
    species = mixture(rcfg)
    obs = OBSERVABLES + (SPECIES_OBSERVABLES if species else ())
    # the rows' pos and active are the grains' (a clump's centre of mass); the trajectory
    # frames also need the component spheres' and the clumps' orientations
    clumps = st.bodies is not None
    asked = tuple({"pos": "grain_pos", "active": "grain_active"}.get(k, k) for k in obs) if clumps else obs
    start_flow_csv(out / "flow.csv", keep_rows=sum(len(r["t"]) for r in rows) if resume else None, species=species)
    traj, traj_every = _trajectory(out, ru, spec, params, channel, st, meta if resume else None)
    frames = (("pos", "active", "vel", "omega", "q") if clumps else ("vel", "omega")) if traj else ()
    summary = {"config": rcfg, "N": N, "nu": nu, "frequency_hz": rcfg["channel"]["frequency_hz_resolved"],
               "H": channel.H, "U": channel.U, "L": channel.L, "eta": rcfg["channel"]["eta_resolved"],
               "modelling": modelling_choices(rcfg, channel), "kernel": spec.kernel,
               "kernel_parts": kernel_parts(spec), "from": from_src,
               "versions": versions(), "warnings": rcfg["warnings"], "status": "running"}
    status, err, lists = "completed", None, {}
    steps_at_start = done
    th = thermo(spec, params, st)
    log(thermo_line(th))
    stepping = 0.0  # the chunks' simulate calls, less what jax compiled in them
    bar = Progress(n_steps, initial=done, desc=sc["name"], enabled=ru["progress"])
    try:
        while done < n_steps:
            n = min(chunk, n_steps - done)
            info = {}
            t_chunk, c_chunk = time.perf_counter(), clock.total
            st, rec = rn.simulate(spec, params, st, n, record_every=every, chunk_steps=chunk,
                                  observables=tuple(dict.fromkeys(asked + frames)),
                                  check_dt_first=False, prepared=True, extra_capacity=extra, info=info)
            stepping += max(time.perf_counter() - t_chunk - (clock.total - c_chunk), 0.0)
            th = thermo(spec, params, st)
            extra, n_realloc = info["extra_capacity"], n_realloc + info["reallocations"]
            n_reruns += info["cadence_reruns"]
            if extra > slack0:
                remember_slack(rcfg, extra)
                slack0 = extra
            lists = info
            if traj:
                _write_frames(traj, rec, done // every, traj_every)
            rec = {k: rec[a] for k, a in zip(obs, asked)}
            done += n
            rows.append(rec)
            append_flow_csv(out / "flow.csv", rec, th)
            ckpt.save(ck_path, st, rows, {"fingerprint": fp, "steps": done, "extra_capacity": extra,
                                          "reallocations": n_realloc, "from": from_src,
                                          "trajectory": traj.state() if traj else None})
            with bar.pause():
                log(thermo_line(th))
            bar.update(done)
    except KeyboardInterrupt:
        status = "interrupted"
        log.note("error: interrupted by the user (Ctrl-C)")
    except rn.SimulationError as e:
        status, err = "failed", str(e)
        log.note(f"error: {e}")
    finally:
        bar.close()
    summary.update(summarise(rows, N, ru, channel, period=1.0 / nu if nu > 0 else None, species=species,
                             counts=rcfg["channel"].get("N_species")))
    flow_warning = summary.get("flow", {}).get("warning")
    if flow_warning:  # the warm-up or the window, judged from the record itself
        log(f"warning: {flow_warning}")
        summary["warnings"] = list(summary["warnings"]) + [flow_warning]
    run_steps = done - steps_at_start
    lists.update(reallocations=n_realloc, extra_capacity=extra, cadence_reruns=n_reruns, check_every=spec.check_every)
    summary.update(status=status, error=err, simulated_time=done * dt, steps=done,
                   resumed_at_step=steps_at_start if resume else None, thermo=th, neighbor_lists=lists)
    if traj:
        summary["trajectory"] = {"format": traj.fmt, "frames": len(traj.times), "frame": "lab",
                                 "interval": traj_every * ru["record_interval"],
                                 "files": ["traj.xyz" if traj.fmt == "xyz" else "traj.pvd", "walls.pvd"]}
    from jaxdem.output.io import to_json

    if species and rows:  # how the mixture separates: segregation.json, segregation.png
        seg = segregation_summary(rows, species, np.asarray(grain_view(st)[2]), channel, window=ru["segregation_window"])
        summary["segregation"] = {k: seg[k] for k in seg if k.endswith("_total") or k.startswith("recovery")}
        summary["segregation"]["index_final"] = seg["index"][-1] if seg.get("index") else None
        (out / "segregation.json").write_text(to_json(seg, indent=1))
        plot_segregation(seg, out / "segregation.png")
    # the time of this call (a resumed run's: since the resume), apart: the pour, jax's
    # compiles (pour included), the stepping (the chunks less their compiles)
    wall = time.perf_counter() - t_call
    summary.update(wall_time_s=wall, pour_time_s=pour_time, compile_time_s=clock.total, stepping_time_s=stepping,
                   stepping_particle_steps_per_s=N * run_steps / stepping if stepping > 0 and run_steps else None,
                   wall_particle_steps_per_s=N * run_steps / wall if wall > 0 and run_steps else None)
    (out / "summary.json").write_text(to_json(summary, indent=2))
    plot_flow(rows, out / "flow.png", summary)
    if status == "completed":
        np.savez(out / "state.npz", **grain_arrays(st), t=np.asarray(st.t),
                 scene=np.asarray(json.dumps(scene_fingerprint(rcfg, channel))))
        ckpt.remove(ck_path)
    if status == "interrupted":
        raise KeyboardInterrupt
    if status == "failed":
        raise rn.SimulationError(err)
    return summary
