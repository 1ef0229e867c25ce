"""The LAMMPS runner of the benchmarks: finds LAMMPS, writes its data files and input
decks, runs it and reads its log.  Every benchmark that runs LAMMPS uses it.

LAMMPS comes from PyPI (``pip install lammps``; the ``lmp`` executable lands next to the
interpreter).  ``find()`` looks at $LAMMPS_BIN, next to this Python, /tmp/lmpvenv/bin/lmp
and ``lmp`` on PATH; ``env(lmp)`` runs it on one thread, with a venv's bundled MPI
libraries on LD_LIBRARY_PATH.

The contact law, the same in both codes (``MODEL``): Hertz, K = 1e5 for a grain pair
(LAMMPS ``hertz k_n`` with F = k_n sqrt(R_eff) xi^{3/2}: k_n = 2e5), linear dashpot
-gamma_n m_eff v_n with gamma_n = 15 (``damping mass_velocity 15``), the total normal
force clamped at >= 0 (``limit_damping``); viscous tangential force capped by Coulomb,
no history (``linear_nohistory``, mu = 0.5, x_gamma_t = 1: eta_t = gamma_n m_eff, which is
jaxdem's gamma_t = 7.5 for a grain pair and 15 (2x) for a grain-wall contact, where
LAMMPS's m_eff = m: the one known difference).  Grains d = m = 1 (density 6/pi),
velocity Verlet, neighbour skin 0.3 (``neighbor 0.3 bin``, checked every step).

Decks: ``closed_deck`` (the closed N = 250 chamber, scenes.chamber), ``bed_deck``
(scenes.bed), ``production_deck`` (the micro-sorter with open ends, exits counted and
grains re-inserted every M steps), ``pairs_deck`` (head-on pairs for the restitution
error).  ``run(lmp, deck)`` runs one and returns ``parse_log``'s numbers.
"""

from __future__ import annotations

import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

DT = 5e-4
RHO = 6.0 / math.pi
MODEL = "hertz 2e5 15.0 damping mass_velocity tangential linear_nohistory 1.0 0.5 limit_damping"
MISSING = ("LAMMPS not found ($LAMMPS_BIN, lmp next to this Python, /tmp/lmpvenv/bin/lmp, lmp on PATH): "
           "install it with\n  python -m pip install lammps\nskipping the comparison.")


def find():
    """The LAMMPS executable, or None."""
    cands = [os.environ.get("LAMMPS_BIN"), str(Path(sys.executable).parent / "lmp"), "/tmp/lmpvenv/bin/lmp",
             shutil.which("lmp"), shutil.which("lmp_serial")]
    for c in cands:
        if c and Path(c).exists():
            return c
    return None


def env(lmp):
    e = dict(os.environ, OMP_NUM_THREADS="1")
    venv_lib = Path(lmp).resolve().parent.parent / "lib"
    if (venv_lib / "libmpi.so.12").exists() or (venv_lib / "mpich").exists():
        e["LD_LIBRARY_PATH"] = f"{venv_lib}:{e.get('LD_LIBRARY_PATH', '')}"
    return e


def command(lmp, deck):
    """The command line of a deck (run in the deck's folder)."""
    return [lmp, "-in", Path(deck).name, "-log", "log.lammps", "-screen", "none", "-nocite"]


# ---------------------------------------------------------------------------------
# data files and decks
# ---------------------------------------------------------------------------------


def write_data(path, pos, lo, hi, vel=None, omega=None, title="jaxdem", types=1):
    """A LAMMPS data file (atom_style sphere, d = 1, density 6/pi: m = 1), with
    velocities and spins if ``vel`` is given."""
    import numpy as np

    lines = [f"LAMMPS data: {title}, N = {len(pos)}", "", f"{len(pos)} atoms", f"{types} atom types", "",
             f"{lo[0]:.15g} {hi[0]:.15g} xlo xhi", f"{lo[1]:.15g} {hi[1]:.15g} ylo yhi",
             f"{lo[2]:.15g} {hi[2]:.15g} zlo zhi", "", "Atoms # sphere", ""]
    lines += [f"{i + 1} 1 1.0 {RHO:.17g} {p[0]:.17g} {p[1]:.17g} {p[2]:.17g}" for i, p in enumerate(pos)]
    if vel is not None:
        om = np.zeros_like(vel) if omega is None else omega
        lines += ["", "Velocities", ""]
        lines += [f"{i + 1} {v[0]:.17g} {v[1]:.17g} {v[2]:.17g} {w[0]:.17g} {w[1]:.17g} {w[2]:.17g}"
                  for i, (v, w) in enumerate(zip(vel, om))]
    Path(path).write_text("\n".join(lines) + "\n")


def head(data, dt=DT, model=MODEL):
    return f"""units lj
atom_style sphere
dimension 3
boundary f f f
newton off
comm_modify vel yes
read_data {data}
neighbor 0.3 bin
neigh_modify every 1 delay 0 check yes
pair_style granular
pair_coeff * * {model}
timestep {dt:.17g}
fix integ all nve/sphere
"""


def _chamber_walls(geo, lid, ends, wall=MODEL, dt=DT):
    """Gravity along the incline, the drive's pseudo-force m A w^2 sin(w t) along y (the
    chamber's frame), base (and lid), end walls, the two slanted side walls; ``wall``: the
    walls' granular model (MODEL: LAMMPS's own wall/gran contact with the pairs' coefficients)."""
    tphi = math.tan(geo["phi"])
    nrm = math.hypot(tphi, 1.0)
    w = 2 * math.pi * geo["nu"]
    th = geo["theta"]
    L = geo["L"]
    zw = f"zplane 0.0 {geo['h']:.15g}" if lid else "zplane 0.0 NULL"
    out = f"""fix grav all gravity 1.0 vector {-math.sin(th):.15g} 0.0 {-math.cos(th):.15g}
variable fy equal {geo['A'] * w * w:.15g}*sin({w:.15g}*step*{dt:.17g})
fix drive all addforce 0.0 v_fy 0.0
fix wz all wall/gran granular {wall} {zw}
"""
    if ends:
        out += f"fix wx all wall/gran granular {wall} xplane 0.0 {geo['H']:.15g}\n"
    return out + f"""region sidep plane 0.0 {L / 2:.15g} 0.0 {tphi / nrm:.15g} {-1.0 / nrm:.15g} 0.0 side in units box
region sidem plane 0.0 {-L / 2:.15g} 0.0 {tphi / nrm:.15g} {1.0 / nrm:.15g} 0.0 side in units box
fix wsp all wall/gran/region granular {wall} region sidep
fix wsm all wall/gran/region granular {wall} region sidem
"""


def closed_deck(d, pos, geo, steps):
    """The closed chamber (scenes.chamber) at rest: base, lid, ends, side walls."""
    d = Path(d)
    d.mkdir(parents=True, exist_ok=True)
    U, H, h = geo["U"], geo["H"], geo["h"]
    write_data(d / "sorter.data", pos, (-1.0, -U / 2 - 1.5, -1.0), (H + 1.0, U / 2 + 1.5, h + 1.0),
               title="jaxdem micro-sorter pour")
    inp = head("sorter.data") + "# jaxdem micro-sorter, closed chamber (no exits), channel frame\n" + \
        _chamber_walls(geo, lid=True, ends=True) + f"thermo_style custom step ke atoms\nthermo {steps}\nrun {steps}\n"
    (d / "in.sorter").write_text(inp)
    return d / "in.sorter"


def bed_deck(d, pos, vel, hi, steps, N):
    """scenes.bed(N): a box of six planes, gravity -z."""
    d = Path(d)
    d.mkdir(parents=True, exist_ok=True)
    write_data(d / "bed.data", pos, (-1.0, -1.0, -1.0), tuple(x + 1.0 for x in hi), vel, title=f"jaxdem scenes.bed({N})")
    inp = head("bed.data") + f"""# scenes.bed({N}): a box of six planes, gravity -z
fix grav all gravity 1.0 vector 0.0 0.0 -1.0
fix wx all wall/gran granular {MODEL} xplane 0.0 {hi[0]:.15g}
fix wy all wall/gran granular {MODEL} yplane 0.0 {hi[1]:.15g}
fix wz all wall/gran granular {MODEL} zplane 0.0 {hi[2]:.15g}
thermo_style custom step ke atoms
thermo {steps}
run {steps}
"""
    (d / "in.bed").write_text(inp)
    return d / "in.bed"


def production_deck(d, pos, vel, omega, geo, n_steps, every, seed=4242, wall=MODEL, dt=DT, pair=MODEL,
                    exits_every_step=False):
    """The micro-sorter with open ends (no end walls, base and lid): every ``every``
    steps the grains past the ends are counted and deleted and as many re-inserted into
    jaxdem's insertion block (shifted to the drive frame, at rest in the lab).  With
    ``exits_every_step`` the grains past the ends are counted and deleted at every step
    (two ``fix evaporate``, as jaxdem does), and re-inserted every ``every`` steps.
    ``wall``, ``pair``: the granular models of the walls and the pairs.  Returns (deck,
    LAMMPS steps)."""
    d = Path(d)
    d.mkdir(parents=True, exist_ok=True)
    N, H, A = geo["N"], geo["H"], geo["A"]
    if not geo["lid"]:
        raise RuntimeError("production: the config has no lid; this deck always has one")
    w = 2 * math.pi * geo["nu"]
    write_data(d / "production.data", pos, geo["domain_lo"], geo["domain_hi"], vel, omega,
               title="jaxdem micro-sorter pour (production job)", types=2)
    nch = -(-n_steps // every)
    ilo, ihi = geo["insert_lo"], geo["insert_hi"]
    blk = f"{ilo[0]:.15g} {ihi[0]:.15g}"
    when = "counted and deleted every step" if exits_every_step else f"checked every {every} steps"
    inp = head("production.data", dt, pair) + "# jaxdem micro-sorter with open ends: drive frame, base + lid, side walls\n" + \
        _chamber_walls(geo, lid=True, ends=False, wall=wall, dt=dt) + \
        f"""# exits: x < 0 (down), x > H (up); {when}
region rdn block INF 0.0 INF INF INF INF units box
region rup block {H:.15g} INF INF INF INF INF units box
region rout union 2 rdn rup
""" + (f"""fix evdn all evaporate 1 {N} rdn {seed + 17}
fix evup all evaporate 1 {N} rup {seed + 29}
variable up equal f_evup
variable dn equal f_evdn
""" if exits_every_step else """variable nup equal count(all,rup)
variable ndn equal count(all,rdn)
variable up equal 0
variable dn equal 0
""") + f"""# re-insertion: jaxdem's lab-frame block shifted by -x_drive(t), velocity -x_drive'(t)
variable ylo equal {ilo[1]:.15g}-{A:.15g}*sin({w:.15g}*step*{dt:.17g})
variable yhi equal {ihi[1]:.15g}-{A:.15g}*sin({w:.15g}*step*{dt:.17g})
variable vin equal -{A * w:.15g}*cos({w:.15g}*step*{dt:.17g})
variable miss equal {N}-atoms
variable sd equal {seed}+v_k
thermo_style custom step atoms ke
thermo 0
region rins block {blk} {ilo[1]:.15g} {ihi[1]:.15g} {ilo[2]:.15g} {ihi[2]:.15g} units box
variable k loop {nch}
label chunk
run {every} post no
""" + ("" if exits_every_step else """variable up equal ${up}+${nup}
variable dn equal ${dn}+${ndn}
delete_atoms region rout
""") + f"""region rins delete
region rins block {blk} ${{ylo}} ${{yhi}} {ilo[2]:.15g} {ihi[2]:.15g} units box
if "${{miss}} > 0" then &
  "create_atoms 2 random ${{miss}} ${{sd}} rins overlap 1.0 maxtry 16 units box" &
  "set type 2 diameter 1.0" &
  "set type 2 density {RHO:.15g}" &
  "set type 2 vx 0.0 vy ${{vin}} vz 0.0 omega 0.0 0.0 0.0" &
  "set type 2 type 1"
print "LMP_FLOW $(step) ${{up}} ${{dn}} $(atoms)"
next k
jump SELF chunk
print "LMP_EXITS up ${{up}} down ${{dn}} waiting $({N}-atoms)"
"""
    (d / "in.production").write_text(inp)
    return d / "in.production", nch * every


def pairs_deck(d, phases, dt, steps, R=0.5):
    """Head-on pairs of unit grains at relative speed 1, no gravity; pair k first touches
    ``phases[k]`` of a step into the third step.  The final velocities go to final.dump."""
    d = Path(d)
    d.mkdir(parents=True, exist_ok=True)
    P = len(phases)
    pos, vel = [], []
    for k, ph in enumerate(phases):
        x = R + 0.5 * (2.0 + ph) * dt
        pos += [(-x, 3.0 * k, 0.0), (x, 3.0 * k, 0.0)]
        vel += [(0.5, 0.0, 0.0), (-0.5, 0.0, 0.0)]
    import numpy as np

    write_data(d / "pairs.data", np.array(pos), (-4, -3, -3), (4, 3 * P, 3), np.array(vel), title="head-on pairs")
    (d / "in.pairs").write_text(head("pairs.data", dt) + f"run {steps}\n"
                                "write_dump all custom final.dump id vx modify format float %.17g sort id\n")
    return d / "in.pairs"


def read_dump_vx(path):
    rows = [ln.split() for ln in Path(path).read_text().splitlines()[9:] if ln.strip()]
    return {int(a): float(b) for a, b in rows}


# ---------------------------------------------------------------------------------
# running and reading the log
# ---------------------------------------------------------------------------------


def parse_log(text):
    """Loop time, steps, atoms, warnings, errors, the version, the last thermo row's
    kinetic energy, and the production deck's exit counts."""
    loops = [(float(a), int(b), int(c), int(e)) for a, b, c, e in
             re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", text)]
    errs = re.findall(r"^ERROR.*$", text, re.M)
    rows = re.findall(r"^\s*(\d+)\s+([0-9.eE+-]+)\s+(\d+)\s*$", text, re.M)
    warnings = {}
    for wmsg in re.findall(r"^WARNING: (.*)$", text, re.M):
        k = re.sub(r"[0-9.]+", "#", wmsg)
        warnings[k] = warnings.get(k, 0) + 1
    out = dict(loop_s=sum(x[0] for x in loops), runs=len(loops), steps=sum(x[2] for x in loops),
               procs=loops[0][1] if loops else None, atoms_end=loops[-1][3] if loops else None,
               errors=errs, lost_atoms="Lost atoms" in text, warnings=warnings,
               version=(re.search(r"LAMMPS \(([^)]*)\)", text) or [None, None])[1],
               ke_trans_per_grain_end=float(rows[-1][1]) if rows else None)
    m = re.search(r"LMP_EXITS up (\d+) down (\d+) waiting (-?\d+)", text)
    if m:
        up, dn, wait = map(int, m.groups())
        out["counts"] = dict(up=up, down=dn, inserted=up + dn - wait, waiting=wait)
    return out


def check(lm, rc, where):
    if rc != 0 or lm["errors"] or lm["lost_atoms"] or not lm["runs"]:
        raise RuntimeError(f"LAMMPS failed in {where} (rc {rc}): {lm['errors'][:3]}, lost atoms: {lm['lost_atoms']}; "
                           f"see {where}/log.lammps")


def run(lmp, deck, timeout=1800):
    """Run ``deck`` in its folder on one core's worth of threads; returns parse_log's
    dict with ``process_s`` (start to exit), ``us_per_step`` (Loop time) and the command."""
    deck = Path(deck)
    (deck.parent / "log.lammps").unlink(missing_ok=True)
    cmd = command(lmp, deck)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=deck.parent, env=env(lmp), capture_output=True, text=True, timeout=timeout)
    total = time.perf_counter() - t0
    log = deck.parent / "log.lammps"
    lm = parse_log(log.read_text(errors="replace") if log.exists() else p.stdout)
    check(lm, p.returncode, str(deck.parent))
    lm.update(process_s=total, us_per_step=1e6 * lm["loop_s"] / max(lm["steps"], 1),
              command=shlex.join(cmd) + f"   (cwd {deck.parent})")
    return lm
