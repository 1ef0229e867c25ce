"""Thesis study: Sec. 4.3, Fig. 4.8: parallel side walls, zero incline.

Run: python experiments/study_fig4_8_parallel.py [--full]   (outputs in experiments/out/fig4_8_parallel/)
"""

from _study import PARALLEL_SCENE, main

BASE = {'channel': {'kind': 'parallel', 'N': 105, 'theta_deg': 0.0, 'A': 2.0, 'H': 19.05}, 'scene': dict(PARALLEL_SCENE)}
AXES = {'seed': [0, 1]}
QUICK_AXES = None

if __name__ == "__main__":
    main("fig4_8_parallel", BASE, AXES, QUICK_AXES)
