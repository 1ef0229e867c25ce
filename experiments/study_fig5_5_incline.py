"""Thesis study: Sec. 5.2, Figs. 5.5-5.7: incline.

Run: python experiments/study_fig5_5_incline.py [--full]   (outputs in experiments/out/fig5_5_incline/)
"""

from _study import main

BASE = {'channel': {'N': 250, 'A': 2.0}}
AXES = {'theta_deg': [1.0, 1.5, 2.0]}
QUICK_AXES = None

if __name__ == "__main__":
    main("fig5_5_incline", BASE, AXES, QUICK_AXES)
