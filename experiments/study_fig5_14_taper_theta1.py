"""Thesis study: Sec. 5.4, Figs. 5.14-5.16: taper at theta = 1 deg (Table 5.2).

Run: python experiments/study_fig5_14_taper_theta1.py [--full]   (outputs in experiments/out/fig5_14_taper_theta1/)
"""

import sys

from _study import taper_study

if __name__ == "__main__":
    taper_study("fig5_14_taper_theta1", 1.0, argv=sys.argv[1:])
