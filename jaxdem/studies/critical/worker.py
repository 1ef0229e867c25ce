"""Worker processes for ``mode = "workers"``: K processes, each pinned to one CPU core,
each holding the walkers w = k, k + K, ... of a search.

XLA:CPU runs one scene on about one core, and a vmapped batch costs no less per copy
than one scene there (measured: experiments/bench/sweep_workers.py), so on a CPU the
walkers of a stencil run in parallel as processes.  Each process compiles its chunk
once and keeps its walkers' states in memory between iterations; only the samples (and,
for a checkpoint, the snapshots) cross the pipe.  A worker is a fresh interpreter,
``python -m jaxdem.studies.critical.worker`` (jax must not be forked, and unlike
multiprocessing's spawn this needs no ``if __name__ == "__main__"`` guard in a script or
a notebook); it pins itself before jax starts.  The protocol is length-prefixed pickles
over the worker's stdin and its original stdout; its prints go to stderr.
"""

from __future__ import annotations

import os
import pickle
import struct
import subprocess
import sys
from typing import Any


def _send(fh, obj):
    b = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    fh.write(struct.pack("<Q", len(b)) + b)
    fh.flush()


def _recv(fh):
    head = fh.read(8)
    if len(head) < 8:
        raise EOFError("the worker process ended")
    (n,) = struct.unpack("<Q", head)
    return pickle.loads(fh.read(n))


def main():  # pragma: no cover - runs in the worker process (tested through Pool)
    out = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray prints cannot break the protocol
    inp = sys.stdin.buffer
    core, rcfg, walker_ids, restore = _recv(inp)
    if core is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {int(core)})
        except OSError:
            pass
    try:
        from jaxdem.engine.backend import setup_jax
        from jaxdem.engine.cache import use_compile_cache

        setup_jax()

        use_compile_cache()
        from jaxdem.studies.critical.sampling import Serial

        own = Serial(rcfg, len(walker_ids), restore=restore, log=lambda *a: None, ids=walker_ids)
        _send(out, ("ok", None))
    except Exception as err:  # noqa: BLE001 - reported to the parent, which raises
        _send(out, ("error", f"{type(err).__name__}: {err}"))
        return
    while True:
        try:
            cmd, arg = _recv(inp)
        except EOFError:
            return
        try:
            if cmd == "run":
                points, warm, window = arg
                samples = own.run(points, warm, window)
                for s, w in zip(samples, walker_ids):
                    s["walker"] = int(w)
                _send(out, ("ok", samples))
            elif cmd == "snapshots":
                _send(out, ("ok", own.snapshots()))
            else:
                _send(out, ("ok", None))
                return
        except KeyboardInterrupt:
            return
        except Exception as err:  # noqa: BLE001
            _send(out, ("error", f"{type(err).__name__}: {err}"))


class Pool:
    """K pinned worker processes holding n walkers between them."""

    def __init__(self, rcfg, n, workers, restore=None):
        k = max(1, min(int(workers), int(n)))
        cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [None]
        self.ids = [list(range(i, n, k)) for i in range(k)]
        self.procs = []
        env = dict(os.environ)
        here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
        env["PYTHONPATH"] = os.pathsep.join([here] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        for i in range(k):
            p = subprocess.Popen([sys.executable, "-m", "jaxdem.studies.critical.worker"], stdin=subprocess.PIPE,
                                 stdout=subprocess.PIPE, env=env)
            rest = None if restore is None else [restore[w] for w in self.ids[i]]
            _send(p.stdin, (cores[i % len(cores)], rcfg, self.ids[i], rest))
            self.procs.append(p)
        for p in self.procs:
            self._get(p)

    def _get(self, p):
        from jaxdem.engine.run import SimulationError

        try:
            status, val = _recv(p.stdout)
        except EOFError:
            status, val = "error", f"worker process {p.pid} ended (exit code {p.poll()}); see its messages above"
        if status == "error":
            self.close()
            raise SimulationError(f"a critical-search worker failed: {val}")
        return val

    def _all(self, msgs):
        for p, m in zip(self.procs, msgs):
            _send(p.stdin, m)
        return [self._get(p) for p in self.procs]

    def run(self, points, warm, window):
        got = self._all([("run", ([points[w] for w in ids], warm, window)) for ids in self.ids])
        out: list[Any] = [None] * len(points)
        for ids, samples in zip(self.ids, got):
            for w, s in zip(ids, samples):
                out[w] = s
        return out

    def snapshots(self):
        got = self._all([("snapshots", None)] * len(self.procs))
        out: list[Any] = [None] * sum(len(i) for i in self.ids)
        for ids, snaps in zip(self.ids, got):
            for w, s in zip(ids, snaps):
                out[w] = s
        return out

    def close(self):
        for p in self.procs:
            try:
                if p.poll() is None:
                    _send(p.stdin, ("stop", None))
                    p.stdin.close()
            except (OSError, BrokenPipeError, ValueError):
                pass
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


if __name__ == "__main__":  # pragma: no cover
    main()
