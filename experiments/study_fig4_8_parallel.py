"""Thesis study: Sec. 4.3, Fig. 4.8: parallel side walls, zero incline.

Run: python experiments/study_fig4_8_parallel.py [--full]   (outputs in experiments/out/fig4_8_parallel/)
"""

from _study import PARALLEL_GUARD, main

BASE = {'channel': {'kind': 'parallel', 'N': 105, 'theta_deg': 0.0, 'A': 2.0, 'H': 19.05}, 'guard': dict(PARALLEL_GUARD)}
AXES = {'seed': [0, 1]}
QUICK_AXES = None

if __name__ == "__main__":
    main("fig4_8_parallel", BASE, AXES, QUICK_AXES)
