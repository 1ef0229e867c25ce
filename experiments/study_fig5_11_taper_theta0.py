"""Thesis study: Sec. 5.4.1, Figs. 5.11-5.13: taper at zero incline (Table 5.2).

Table 5.2 keeps H and the area fraction fixed as the taper phi varies: U = L + 2 H tan(phi)
and N from eq. 5.4 (105, 168, 250, 360, 540).  Each (phi, N) pair changes the static
shapes (capacity, exit plane), so each is its own sweep group; phi = 0 is the parallel
channel.  Run: python experiments/study_fig5_11_taper_theta0.py [--full]
"""

import copy

from _study import main
from jaxdem import sweep

BASE = {'channel': {'theta_deg': 0.0, 'A': 2.0, 'L': 8.0, 'H': 19.0526}}
TABLE_5_2 = [(0.0, 105), (15.0, 168), (30.0, 250), (45.0, 360), (60.0, 540)]

if __name__ == "__main__":
    import sys
    from pathlib import Path

    rows = []
    for phi, N in TABLE_5_2:
        base = copy.deepcopy(BASE)
        base["channel"].update(phi_deg=phi, N=N)
        if phi == 0.0:
            base["channel"]["kind"] = "parallel"
        for r in main(f"fig5_11_taper_theta0/phi{phi:g}", base, {"seed": [0]}, argv=sys.argv[1:]):
            rows.append(dict(r, phi_deg=phi))
    out = Path(__file__).parent / "out" / "fig5_11_taper_theta0"
    sweep.plot_sweep(rows, {"frequency_hz": None, "phi_deg": [p for p, _ in TABLE_5_2]}, out)
