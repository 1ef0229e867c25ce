"""Thesis study: Sec. 5.3, Figs. 5.8-5.10: area fraction (Table 5.1).

Run: python experiments/study_fig5_8_area_fraction.py [--full]   (outputs in experiments/out/fig5_8_area_fraction/)
"""

from _study import main

BASE = {'channel': {'theta_deg': 1.0, 'A': 2.0}}
AXES = {'N': [150, 200, 250]}
QUICK_AXES = None

if __name__ == "__main__":
    main("fig5_8_area_fraction", BASE, AXES, QUICK_AXES)
