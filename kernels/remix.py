"""REMIX SPH (Sandnes et al. 2025, J. Comput. Phys.; SWIFT's ``src/hydro/REMIX``): the scheme
and its constants, which every backend's implementation shares (kernels/reference/remix.py,
brute-force numpy, is the one the others are checked against).

What differs from the standard scheme (hydro.scheme = "remix"):

* The density is evolved, d rho_i/dt = sum_j m_j (rho_i / rho_j) v_ij . G_ij, plus a
  normalising term that pulls it towards the mass it represents, alpha_n m_j |v_ij|
  S_i (m0_i - 1) rho_i |G_ij| / rho_ij (m0_i = sum_j V_j W_ij(h_i), V = m / rho, S_i the
  vacuum switch), plus diffusion of rho between particles of one material.  Only h comes
  from the kernel sum (its usual solve); the density stays as evolved, so a density step
  between two materials stays a step.
* The kernel is the linear-order reproducing kernel W~_ij = A_i (1 + B_i . x_ij) Wbar_ij
  built on the mean kernel Wbar_ij = (W(r, h_i) + W(r, h_j)) / 2 from its geometric moments
  m0, m1, m2 (sums of V_j Wbar, V_j x_ij Wbar, V_j x_ij x_ij Wbar; x_ij = x_i - x_j), so that
  sum_j V_j W~_ij = 1 and sum_j V_j x_ij W~_ij = 0; G_ij is its gradient with respect to x_i,
  with the grad-h terms of the moments taken through grad h (estimated with the normalised
  kernel W_ij / m0_i).  Where h B is large (a free surface), G blends towards the standard
  kernel gradient (the vacuum switch S = exp(-(h |B| - 0.8)^2 / (2 0.2^2)) above 0.8).
* The equations of motion use the antisymmetric G_mean = (G_ij - G_ji) / 2:
  dv_i/dt = -sum_j m_j (P_i + P_j + Q_i + Q_j) / (rho_i rho_j) G_mean, du_i/dt = sum_j m_j
  (P_i + Q_i) / (rho_i rho_j) v_ij . G_mean, so momentum and energy are conserved.
* Viscosity: Q_i = (a + b Balsara_i) rho_i (-alpha c_i mu_i + beta mu_i^2) / 2 with the
  velocities reconstructed linearly to the pair's midpoint (slope-limited, less so in shear:
  times 1 - Balsara) and mu_i = min(0, v~_ij . x_ij / h_i / (r^2 / h_i^2 + epsilon^2)).  The
  Balsara switch uses the normalised-kernel velocity gradient.  Diffusion of u and rho
  between particles of one material, with the same reconstruction, at a rate (a + b
  Balsara_ij) |v~_ij|.

A particle at h_max takes the standard kernel (A = 1, B = 0), and a pair with one has no
viscosity, normalising or diffusion terms, as in SWIFT.  The evolved density is kicked as
SWIFT kicks it: by at most half of itself, and never below a particle's own term of its
kernel sum, m W(0, h), where its rate is zeroed.  The constants are those of the paper and
SWIFT's ``hydro_parameters.h``.  Pairs: the density sums of particle i (its h, m0 and grad
m0) take the j within i's support; the gradient sums (the moments, whose mean kernel is not
zero where j's support alone reaches i) and the force sums take the j within either
support, as SWIFT's loops do (its gradient loop is of the force loop's kind).
"""

VISCOSITY_ALPHA = 1.5
VISCOSITY_BETA = 3.0
VISCOSITY_EPSILON = 0.1
VISCOSITY_A, VISCOSITY_B = 2.0 / 3.0, 1.0 / 3.0  # Q's weight: a + b Balsara
DIFFUSION_U = (0.05, 0.95)  # diffusion rate of u: a + b Balsara_ij
DIFFUSION_RHO = (0.05, 0.95)
NORMALISING_ALPHA = 1.0
SLOPE_LIMITER_WIDTH = 0.04  # the exp's denominator in the slope limiter's close-pair factor
VACUUM_OFFSET, VACUUM_WIDTH = 0.8, 0.2  # h |B| above which the vacuum switch falls, and how fast
AT_H_MAX = 0.999  # h above this fraction of h_max counts as at h_max

# the 6 components of a symmetric 3x3 matrix: (0,0), (1,1), (2,2), (0,1), (0,2), (1,2)
PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
