"""Where the production job's whole process spends its time, on one core.

The command is side_by_side.py's production job at jaxdem's own default dt (``jaxdem run
configs/baseline.toml`` at 10 Hz, flat walls, no warm-up), run in a fresh process with
warm caches (one untimed run first):

* **phases**, from the command's own log lines, stamped as they arrive (``--repeats``
  runs, median): the start (the interpreter, ``import jaxdem``, the scene file, the cached
  pour), the set-up (neighbour and wall lists, the first forces, the first thermo line:
  their programs traced, lowered and loaded from the compile cache), the first chunk
  (its program's trace and load, and its steps), the stepping of the other chunks (the
  steps and what the host does between chunks: records, flow.csv, the checkpoint), the
  outputs (the flow statistics, summary.json, flow.png, state.npz) and the exit;
* **where the CPU goes**, one more run under ``perf record -e cpu-clock`` where perf
  samples this machine: the share of the samples in the Python interpreter, jaxdem's
  fused kernels (per kernel), the code XLA generated for the step's other operations,
  XLA's runtime (its thunk executor and the custom-call dispatch), the C library and the
  operating system.  The whole process is sampled; the shares of the stepping alone are
  the kernels', XLA's code's and its runtime's.

Writes experiments/bench/process_profile.json.

    taskset -c 1 python experiments/bench/process_profile.py [--time 300] [--repeats 3]
"""

from __future__ import annotations

import argparse
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(HERE))

import harness  # noqa: E402

SETS = ("channel.frequency_hz=10", "run.warmup=0", "contact.wall_model=flat", "run.progress=false")
# what a sample's shared object says of the program part it ran
PARTS = (("jaxdem_kernels", "jaxdem's fused kernels"), ("[JIT]", "XLA's generated code"),
         ("libjax_common", "XLA's runtime"), ("libpython", "the Python interpreter"),
         ("[kernel", "the operating system"), ("libc.so", "the C library"))


def command(T, out):
    jbin = Path(sys.executable).with_name("jaxdem")
    cmd = [str(jbin) if jbin.exists() else sys.executable, *([] if jbin.exists() else ["-m", "jaxdem"]), "run",
           str(REPO / "configs" / "baseline.toml")]
    for s in SETS + (f"scene.duration={T:g}",):
        cmd += ["--set", s]
    return cmd + ["--out", str(out), "--overwrite", "--no-progress"]


def stamped(cmd):
    """(seconds since start of each log line, the line), and the process's whole time."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO)
    lines = []
    assert p.stdout is not None
    for line in p.stdout:
        lines.append((time.perf_counter() - t0, line.rstrip()))
    rc = p.wait()
    if rc:
        raise RuntimeError(f"{' '.join(cmd)} exited with {rc}:\n" + "\n".join(ln for _, ln in lines[-10:]))
    return lines, time.perf_counter() - t0


def phases(lines, total):
    """The phases' seconds from the log: its thermo lines (``t <time>``) mark the chunks."""
    thermo = [(s, float(m.group(1))) for s, ln in lines if (m := re.match(r"jaxdem: t (\S+) ", ln))]
    pour = next(s for s, ln in lines if "pour:" in ln)
    done = next(s for s, ln in lines if "completed:" in ln)
    (t_set, _), (t_one, tau_one) = thermo[0], thermo[1]
    t_last, tau_last = thermo[-1]
    per = [(b - a) / (tb - ta) for (a, ta), (b, tb) in zip(thermo[1:], thermo[2:])]
    return {"start_s": pour, "set_up_s": t_set - pour, "first_chunk_s": t_one - t_set, "first_chunk_time": tau_one,
            "stepping_s": t_last - t_one, "stepping_time": tau_last - tau_one, "outputs_s": done - t_last,
            "exit_s": total - done, "process_s": total, "stepping_s_per_time_unit": statistics.median(per)}


def perf_shares(cmd, work):
    """{part: share of the samples}, {kernel symbol: share}, or (None, None) without perf."""
    perf = shutil.which("perf")
    if perf is None:
        return None, None
    data = work / "perf.data"
    r = subprocess.run([perf, "record", "-e", "cpu-clock", "-F", "999", "-o", str(data), "--", *cmd],
                       capture_output=True, text=True, cwd=REPO)
    if r.returncode or not data.exists():
        return None, None

    def report(sort):
        txt = subprocess.run([perf, "report", "-i", str(data), "--sort", sort, "--stdio"], capture_output=True,
                             text=True).stdout
        return [(float(m.group(1)) / 100, m.group(2).strip()) for m in re.finditer(r"^\s+([\d.]+)%\s+(.+)$", txt, re.M)]

    parts = {name: 0.0 for _, name in PARTS} | {"other": 0.0}
    for share, dso in report("dso"):
        parts[next((name for key, name in PARTS if key in dso), "other")] += share
    kernels = {}
    for share, row in report("dso,sym"):
        if "jaxdem_kernels" in row:
            m = re.search(r"\(anonymous namespace\)::(\w+)<", row)
            name = m.group(1) if m else "the FFI call's dispatch"
            kernels[name] = kernels.get(name, 0.0) + share
    return parts, kernels


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--time", type=float, default=300.0, help="time units of the production job (default 300)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-perf", action="store_true", help="leave out the perf run")
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="process_profile_"))
    cmd = command(a.time, work / "run")
    print("warm-up run:", " ".join(cmd), flush=True)
    stamped(cmd)
    runs = []
    for k in range(a.repeats):
        lines, total = stamped(cmd)
        runs.append(phases(lines, total))
        print(f"run {k}: " + ", ".join(f"{key} {v:.3g}" for key, v in runs[-1].items()), flush=True)
    median = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
    parts, kernels = (None, None) if a.no_perf else perf_shares(cmd, work)
    if parts:
        print("perf: " + ", ".join(f"{k} {v:.1%}" for k, v in parts.items()))
    shown = ["jaxdem", "run", "configs/baseline.toml", *cmd[3:-4], "--out", "DIR"]
    res = dict(time_units=a.time, command=" ".join(shown), runs=runs, median=median,
               perf_parts=parts, perf_kernels=kernels)
    harness.write_json(HERE / "process_profile.json", res)
    shutil.rmtree(work, ignore_errors=True)
    print(f"wrote {HERE / 'process_profile.json'}")


if __name__ == "__main__":
    main()
