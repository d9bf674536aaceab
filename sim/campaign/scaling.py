"""Leinhardt & Stewart's (2012, ApJ 745:79; "LS12") scaling law for the largest remnant of a
collision between gravity-dominated bodies, and its fit to a sweep's table.

Quantities (SI: kg, m, m/s, J/kg):

- reduced mass mu = M_p M_t / M_tot, with M_p <= M_t the projectile and target;
- Q_R = mu V_i^2 / (2 M_tot), the specific impact energy in the centre-of-mass frame;
- R_C1 = (3 M_tot / (4 pi rho_1))^(1/3), the radius of the combined mass at rho_1 = 1000 kg/m^3;
- Q*_RD,gamma=1 = c* (4/5) pi rho_1 G R_C1^2, the catastrophic disruption energy of equal
  masses, head on (LS12 eq. 28);
- for the mass ratio gamma = M_p / M_t, Q*_RD = Q*_RD,gamma=1 ((1 + gamma)^2 / (4 gamma))^(2 / (3 mu_bar) - 1)
  (LS12 eq. 23);
- for the angle, only the interacting part of the projectile counts: its mass fraction
  alpha = (3 R_p l^2 - l^3) / (4 R_p^3), with l = (R_t + R_p)(1 - b) the overlapping length
  (alpha = 1 when l >= 2 R_p), mu_alpha = alpha M_p M_t / (alpha M_p + M_t), and
  Q'*_RD = (mu / mu_alpha)^(2 - 3 mu_bar / 2) Q*_RD (LS12 eq. 15);
- the universal law, M_lr / M_tot = 1 - Q_R / (2 Q'*_RD) for Q_R < 1.8 Q'*_RD (LS12 eq. 5),
  and 0.1 (Q_R / (1.8 Q'*_RD))^-1.5 beyond, in the super-catastrophic regime (LS12 eq. 44).

c* and mu_bar are what a campaign measures.  LS12's values: c* = 1.9 +- 0.3 and
mu_bar = 0.36 +- 0.01 for their small bodies' principal disruption curve, and c* = 5 +- 2,
mu_bar = 1/3 for hydrodynamic planets, which are the reference here (HYDRODYNAMIC).  These
are the figures later papers quote from LS12; the paper itself was not at hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

G_SI = 6.6743e-11  # m^3 / (kg s^2), CODATA 2018, as sim/units.py
RHO_1 = 1000.0  # kg/m^3: LS12's reference density for R_C1
SUPERCATASTROPHIC = 1.8  # Q_R / Q'*_RD beyond which the law is the power law
SUPERCATASTROPHIC_SLOPE = -1.5


@dataclass(frozen=True)
class Law:
    c_star: float
    mu_bar: float
    c_star_error: float = 0.0
    mu_bar_error: float = 0.0


HYDRODYNAMIC = Law(5.0, 1.0 / 3.0, 2.0, 0.0)  # LS12's hydrodynamic planets
SMALL_BODIES = Law(1.9, 0.36, 0.3, 0.01)  # LS12's principal disruption curve


def reduced_mass(m_projectile, m_target):
    return m_projectile * m_target / (m_projectile + m_target)


def specific_impact_energy(m_projectile, m_target, speed):
    """Q_R = mu V_i^2 / (2 M_tot) [J/kg] for masses in kg and the speed at contact in m/s."""
    return reduced_mass(m_projectile, m_target) * speed**2 / (2.0 * (m_projectile + m_target))


def interacting_fraction(r_projectile, r_target, b):
    """alpha: the mass fraction of the projectile in the target's path at impact parameter b."""
    r_p, r_t, b = np.broadcast_arrays(*(np.asarray(x, float) for x in (r_projectile, r_target, b)))
    overlap = (r_t + r_p) * (1.0 - b)
    alpha = (3.0 * r_p * overlap**2 - overlap**3) / (4.0 * r_p**3)
    return np.where(overlap >= 2.0 * r_p, 1.0, alpha)


def disruption_energy(m_projectile, m_target, r_projectile, r_target, b, c_star, mu_bar):
    """Q'*_RD [J/kg]: the Q_R that leaves half the total mass in the largest remnant, for
    this mass ratio and impact parameter (masses in kg, radii in m)."""
    m_p, m_t = np.asarray(m_projectile, float), np.asarray(m_target, float)
    total = m_p + m_t
    r_c1 = (3.0 * total / (4.0 * math.pi * RHO_1)) ** (1.0 / 3.0)
    equal_head_on = c_star * 0.8 * math.pi * RHO_1 * G_SI * r_c1**2
    gamma = m_p / m_t
    mass_ratio = ((1.0 + gamma) ** 2 / (4.0 * gamma)) ** (2.0 / (3.0 * mu_bar) - 1.0)
    alpha = interacting_fraction(r_projectile, r_target, b)
    mu, mu_alpha = reduced_mass(m_p, m_t), alpha * m_p * m_t / (alpha * m_p + m_t)
    return equal_head_on * mass_ratio * (mu / mu_alpha) ** (2.0 - 1.5 * mu_bar)


def largest_remnant_fraction(energy_ratio):
    """M_lr / M_tot for Q_R / Q'*_RD (LS12's universal law, with its super-catastrophic branch)."""
    x = np.asarray(energy_ratio, float)
    power = 0.1 * (np.maximum(x, SUPERCATASTROPHIC) / SUPERCATASTROPHIC) ** SUPERCATASTROPHIC_SLOPE
    return np.where(x < SUPERCATASTROPHIC, 1.0 - 0.5 * x, power)


@dataclass(frozen=True)
class Fit:
    """The law fitted to a table: c* (and mu_bar when fitted) with their standard errors,
    the rows used, and the r.m.s. residual of M_lr / M_tot."""

    law: Law
    fitted_mu_bar: bool
    rows: int
    rms_residual: float
    note: str = ""

    def as_dict(self) -> dict:
        return {
            "c_star": self.law.c_star,
            "c_star_error": self.law.c_star_error,
            "mu_bar": self.law.mu_bar,
            "mu_bar_error": self.law.mu_bar_error if self.fitted_mu_bar else None,
            "mu_bar_fitted": self.fitted_mu_bar,
            "rows": self.rows,
            "rms_residual": self.rms_residual,
            "note": self.note,
        }

    def describe(self) -> str:
        mu = (
            f"mu_bar = {self.law.mu_bar:.3f} +- {self.law.mu_bar_error:.3f}"
            if self.fitted_mu_bar
            else f"mu_bar = {self.law.mu_bar:.4g} (held)"
        )
        return (
            f"LS12 fit to {self.rows} runs: c* = {self.law.c_star:.3g} +- {self.law.c_star_error:.2g}, {mu}; "
            f"r.m.s. residual of M_lr/M_tot {self.rms_residual:.3f}" + (f" ({self.note})" if self.note else "")
        )


def fit_law(
    largest_fraction, m_projectile, m_target, r_projectile, r_target, b, q_r, *, fit_mu_bar: bool | None = None
) -> Fit:
    """Fit c* (and mu_bar, where the table spans more than one mass ratio or angle, or
    ``fit_mu_bar`` says so) of the universal law to M_lr / M_tot against Q_R, by least
    squares on the rows the linear branch describes: 0.1 < M_lr / M_tot < 0.95 (below,
    the super-catastrophic branch; above, merging, where the law does not apply), and
    b <= R_t / (R_t + R_p) (beyond, the projectile's centre misses the target: LS12's
    hit-and-run regime, whose largest remnant is the target, whatever the energy).
    Standard errors from the covariance, scaled by the residuals (scipy.optimize.curve_fit)."""
    from scipy.optimize import curve_fit

    columns = [np.asarray(c, float) for c in (largest_fraction, m_projectile, m_target, r_projectile, r_target, b, q_r)]
    y, m_p, m_t, r_p, r_t, b, q = columns
    with np.errstate(invalid="ignore"):
        grazing = b > r_t / (r_t + r_p)
        use = np.isfinite(np.stack(columns)).all(axis=0) & (y > 0.1) & (y < 0.95) & ~grazing
    n = int(use.sum())
    geometry = {(round(float(g), 6), round(float(a), 6)) for g, a in zip(m_p[use] / m_t[use], b[use])}
    if fit_mu_bar is None:
        fit_mu_bar = len(geometry) > 1
    parameters = 2 if fit_mu_bar else 1
    if n < parameters + 1:
        raise ValueError(
            f"{n} runs in the disruption regime (0.1 < M_lr/M_tot < 0.95, not hit-and-run); "
            f"the fit needs at least {parameters + 1}"
        )
    y, m_p, m_t, r_p, r_t, b, q = (c[use] for c in (y, m_p, m_t, r_p, r_t, b, q))

    def model(_, c_star, mu_bar=HYDRODYNAMIC.mu_bar):
        return 1.0 - 0.5 * q / disruption_energy(m_p, m_t, r_p, r_t, b, c_star, mu_bar)

    start = [HYDRODYNAMIC.c_star] + ([HYDRODYNAMIC.mu_bar] if fit_mu_bar else [])
    bounds = ([1e-3] + ([0.2] if fit_mu_bar else []), [1e3] + ([0.7] if fit_mu_bar else []))
    values, covariance = curve_fit(model, np.zeros(n), y, p0=start, bounds=bounds)
    errors = np.sqrt(np.diag(covariance)) if np.all(np.isfinite(covariance)) else np.full(parameters, math.nan)
    residual = float(np.sqrt(np.mean((model(None, *values) - y) ** 2)))
    law = Law(
        float(values[0]),
        float(values[1]) if fit_mu_bar else HYDRODYNAMIC.mu_bar,
        float(errors[0]),
        float(errors[1]) if fit_mu_bar else 0.0,
    )
    note = "" if n > parameters else "as many runs as parameters: no uncertainty"
    return Fit(law, fit_mu_bar, n, residual, note)
