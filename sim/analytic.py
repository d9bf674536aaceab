"""Analytic and exact reference solutions of the verification problems.

- The exact solution of the Riemann problem for an ideal gas (Toro 2009, chapter 4): a
  Newton iteration for the star-region pressure, then sampling at x / t.
- The Sedov-Taylor blast radius r_s = xi0 (E t^2 / rho0)^(1/5) in three dimensions.
- The Noh implosion: post-shock density ((gamma + 1) / (gamma - 1))^3 rho0 behind the
  shock at r = t u0 (gamma - 1) / 2, and rho0 (1 + u0 t / r)^2 in the infall ahead of it.
"""

from __future__ import annotations

import math

import numpy as np

# Sedov-Taylor similarity constant xi0 in 3-D (Kamm & Timmes 2007, table values)
SEDOV_XI0 = {5.0 / 3.0: 1.15167, 1.4: 1.03275}


def _pressure_function(p, rho, pk, ck, gamma):
    """Toro's f_K(p) and its derivative for one side of the Riemann problem."""
    if p > pk:  # shock
        a = 2.0 / ((gamma + 1.0) * rho)
        b = (gamma - 1.0) / (gamma + 1.0) * pk
        root = math.sqrt(a / (p + b))
        return (p - pk) * root, root * (1.0 - 0.5 * (p - pk) / (b + p))
    ratio = p / pk  # rarefaction
    f = 2.0 * ck / (gamma - 1.0) * (ratio ** ((gamma - 1.0) / (2.0 * gamma)) - 1.0)
    return f, ratio ** (-(gamma + 1.0) / (2.0 * gamma)) / (rho * ck)


def riemann_star_state(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma):
    """Pressure and velocity of the star region."""
    c_l = math.sqrt(gamma * p_l / rho_l)
    c_r = math.sqrt(gamma * p_r / rho_r)
    if 2.0 * (c_l + c_r) / (gamma - 1.0) <= u_r - u_l:
        raise ValueError("the initial states generate a vacuum")
    p = max(1e-12, 0.5 * (p_l + p_r) - 0.125 * (u_r - u_l) * (rho_l + rho_r) * (c_l + c_r))
    for _ in range(100):
        f_l, df_l = _pressure_function(p, rho_l, p_l, c_l, gamma)
        f_r, df_r = _pressure_function(p, rho_r, p_r, c_r, gamma)
        step = (f_l + f_r + u_r - u_l) / (df_l + df_r)
        p_new = max(1e-12, p - step)
        if abs(p_new - p) < 1e-14 * (p_new + p):
            p = p_new
            break
        p = p_new
    f_l, _ = _pressure_function(p, rho_l, p_l, c_l, gamma)
    f_r, _ = _pressure_function(p, rho_r, p_r, c_r, gamma)
    return p, 0.5 * (u_l + u_r) + 0.5 * (f_r - f_l)


def riemann_solution(x, t, x0, left, right, gamma):
    """Density, velocity and pressure at positions x and time t > 0 of the Riemann
    problem with states left = (rho, u, p) for x < x0 and right for x > x0."""
    rho_l, u_l, p_l = left
    rho_r, u_r, p_r = right
    p_star, u_star = riemann_star_state(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma)
    g = gamma
    c_l = math.sqrt(g * p_l / rho_l)
    c_r = math.sqrt(g * p_r / rho_r)
    s = (np.asarray(x, dtype=np.float64) - x0) / t
    rho = np.empty_like(s)
    u = np.empty_like(s)
    p = np.empty_like(s)
    gm = (g - 1.0) / (g + 1.0)

    def side(mask, rho_k, u_k, p_k, c_k, sign):
        """Fill the points on one side of the contact; sign = -1 left, +1 right."""
        sk = s[mask]
        if p_star > p_k:  # shock
            rho_star = rho_k * (p_star / p_k + gm) / (gm * p_star / p_k + 1.0)
            speed = u_k + sign * c_k * math.sqrt((g + 1.0) / (2.0 * g) * p_star / p_k + (g - 1.0) / (2.0 * g))
            behind = sign * (sk - speed) < 0
            rho[mask] = np.where(behind, rho_star, rho_k)
            u[mask] = np.where(behind, u_star, u_k)
            p[mask] = np.where(behind, p_star, p_k)
            return
        rho_star = rho_k * (p_star / p_k) ** (1.0 / g)
        c_star = c_k * (p_star / p_k) ** ((g - 1.0) / (2.0 * g))
        head = u_k + sign * c_k
        tail = u_star + sign * c_star
        outside = sign * (sk - head) > 0
        inside_fan = ~outside & (sign * (sk - tail) > 0)
        fan_u = 2.0 / (g + 1.0) * (-sign * c_k + (g - 1.0) / 2.0 * u_k + sk)
        fan_c = 2.0 / (g + 1.0) * (c_k - sign * (g - 1.0) / 2.0 * (u_k - sk))
        fan_rho = rho_k * (fan_c / c_k) ** (2.0 / (g - 1.0))
        fan_p = p_k * (fan_c / c_k) ** (2.0 * g / (g - 1.0))
        rho[mask] = np.where(outside, rho_k, np.where(inside_fan, fan_rho, rho_star))
        u[mask] = np.where(outside, u_k, np.where(inside_fan, fan_u, u_star))
        p[mask] = np.where(outside, p_k, np.where(inside_fan, fan_p, p_star))

    left_of_contact = s < u_star
    side(left_of_contact, rho_l, u_l, p_l, c_l, -1.0)
    side(~left_of_contact, rho_r, u_r, p_r, c_r, +1.0)
    return rho, u, p


def sedov_radius(energy: float, density: float, t: float, gamma: float) -> float:
    """Shock radius of the 3-D Sedov-Taylor blast."""
    for g, xi0 in SEDOV_XI0.items():
        if abs(g - gamma) < 1e-9:
            return xi0 * (energy * t * t / density) ** 0.2
    raise ValueError(f"Sedov constant xi0 tabulated for gamma in {sorted(SEDOV_XI0)}, not {gamma}")


def noh_density(r, t: float, gamma: float, density: float = 1.0, speed: float = 1.0):
    """Density of the 3-D Noh implosion at radius r and time t."""
    r = np.asarray(r, dtype=np.float64)
    shock = 0.5 * (gamma - 1.0) * speed * t
    post = density * ((gamma + 1.0) / (gamma - 1.0)) ** 3
    with np.errstate(divide="ignore"):
        pre = density * (1.0 + speed * t / r) ** 2
    return np.where(r < shock, post, pre)
