"""Thesis study: Sec. 5.4, Figs. 5.11-5.13: taper at theta = 0 deg (Table 5.2).

Run: python experiments/study_fig5_11_taper_theta0.py [--full]   (outputs in experiments/out/fig5_11_taper_theta0/)
"""

import sys

from _study import taper_study

if __name__ == "__main__":
    taper_study("fig5_11_taper_theta0", 0.0, argv=sys.argv[1:])
