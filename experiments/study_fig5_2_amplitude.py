"""Thesis study: Sec. 5.1, Figs. 5.2-5.4: amplitude.

Run: python experiments/study_fig5_2_amplitude.py [--full]   (outputs in experiments/out/fig5_2_amplitude/)
"""

from _study import main

BASE = {'channel': {'N': 250, 'theta_deg': 1.0}}
AXES = {'A': [1.0, 1.5, 2.0, 2.25, 2.5]}
QUICK_AXES = {'A': [1.0, 2.5]}

if __name__ == "__main__":
    main("fig5_2_amplitude", BASE, AXES, QUICK_AXES)
