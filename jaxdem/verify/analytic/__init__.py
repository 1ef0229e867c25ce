"""Reference solutions that the validation tests compare the DEM engine against.

Numpy (no scipy).  beta(e) and the Tsuji alpha(e) have one definition, the engine's,
imported from :mod:`jaxdem.engine.contact.damping` (numpy in, numpy out); tests/test_analytic.py
checks both against independent ODE integrals.  Units are dimensionless (grain
diameter d = 1, grain mass m = 1, g = 1), but every formula here is dimensionally
homogeneous, so any consistent unit system works.

Contents

* Hertz impact: contact duration and peak overlap (:func:`hertz_contact_duration`,
  :func:`hertz_peak_overlap`).
* Linear spring-dashpot: beta(e), gamma_n(e) and the exact inverse e(gamma_n), the
  contact duration, and the exact solution for the *clamped* (non-attractive) force
  (:func:`linear_beta`, :func:`linear_gamma_n_from_e`, :func:`linear_restitution`,
  :func:`linear_contact_duration`, :func:`linear_restitution_clamped`,
  :func:`linear_contact_duration_clamped`).
* The Tsuji damping factor alpha(e) (:func:`tsuji_alpha`, from :mod:`jaxdem.engine.contact.damping`).
* A fine-step RK4 integration of an arbitrary 1D normal contact law
  (:func:`integrate_normal_impact`) and wrappers for the laws of the engine
  (:func:`restitution_hertz_dashpot`, :func:`restitution_linear_dashpot`,
  :func:`restitution_hertz_tsuji`, :func:`restitution_brilliantov`).
* Oblique impact of a solid sphere on a flat wall in the gross-sliding regime
  (:func:`oblique_sliding`, :func:`sliding_regime`).
* Acceleration down an incline (:func:`incline_acceleration`).

Sign conventions of the normal contact: xi >= 0 is the overlap, xi_dot = d xi/dt
(> 0 while the grains approach, i.e. xi_dot = -v_n with v_n = v_ij . n), forces are
magnitudes along the normal, positive = repulsive.  The 1D contact equation is

    m_eff xi'' = -F(xi, xi'),      xi(0) = 0,  xi'(0) = v0 > 0,

and the coefficient of normal restitution is e = -xi'(t_c) / v0.
"""

from jaxdem.engine.contact.damping import linear_beta, tsuji_alpha
from jaxdem.verify.analytic.closed_forms import (
    HERTZ_TC_CONSTANT,
    HERTZ_TC_CONSTANT_EXACT,
    hertz_contact_duration,
    hertz_peak_overlap,
    incline_acceleration,
    linear_contact_duration,
    linear_contact_duration_clamped,
    linear_gamma_n_from_e,
    linear_restitution,
    linear_restitution_clamped,
    oblique_sliding,
    sliding_regime,
)
from jaxdem.verify.analytic.impact import (
    ImpactResult,
    integrate_normal_impact,
    restitution_brilliantov,
    restitution_hertz_dashpot,
    restitution_hertz_tsuji,
    restitution_linear_dashpot,
)

__all__ = [
    "HERTZ_TC_CONSTANT",
    "HERTZ_TC_CONSTANT_EXACT",
    "hertz_contact_duration",
    "hertz_peak_overlap",
    "linear_beta",
    "linear_gamma_n_from_e",
    "linear_restitution",
    "linear_contact_duration",
    "linear_restitution_clamped",
    "linear_contact_duration_clamped",
    "tsuji_alpha",
    "ImpactResult",
    "integrate_normal_impact",
    "restitution_hertz_dashpot",
    "restitution_linear_dashpot",
    "restitution_hertz_tsuji",
    "restitution_brilliantov",
    "oblique_sliding",
    "sliding_regime",
    "incline_acceleration",
]
