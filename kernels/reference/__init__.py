"""The reference backend: brute-force O(N^2) numpy, for tests and tiny scenes.

It shares no code with the fast backends beyond the kernel constants: every pair is found
by comparing all distances, the neighbour reach is computed by gathering instead of
scattering, and gravity is a direct sum.  Use it to check the others (a few thousand
particles at most: memory grows as chunk x N).
"""

from __future__ import annotations

import numpy as np

from ..arrays import ALL_ARRAYS, INTEGER_ARRAYS, VECTOR_ARRAYS
from ..equation_of_state import COUNTS as EOS_COUNTS
from ..equation_of_state import MaterialTable
from ..host_steps import limited_change, particle_timesteps, slab_field
from ..interface import Backend, StageStats
from ..interface_density import interface_densities
from ..params import SOFTENING_SUPPORT, ExternalParams, GravityParams, HydroParams
from . import eos, remix

CHUNK_ELEMENTS = 1_000_000  # pairs held in memory at once


class ReferenceBackend(Backend):
    name = "reference"
    hydro_schemes = frozenset({"standard", "remix"})

    def __init__(self, n: int, *, precision: str = "f64", device: str = "cpu", threads: int = 0, periodic_box=None):
        super().__init__(n, precision=precision, device=device, threads=threads, periodic_box=periodic_box)
        if device != "cpu":
            raise RuntimeError(f"device {device!r} is not available to the reference backend; available: cpu")
        self._a: dict[str, np.ndarray] = {}
        for name in ALL_ARRAYS:
            if name in VECTOR_ARRAYS:
                self._a[name] = np.zeros((n, 3), dtype=self.real)
            else:
                self._a[name] = np.zeros(n, dtype=np.int32 if name in INTEGER_ARRAYS else self.real)
        self._reach = np.zeros(n, dtype=self.real)
        self._remix = None  # hydro.scheme = "remix": the kernel state of the last density pass
        self._density_full = None  # remix: the evolved density at the last kick (a["density"] is the predicted one)
        self._evolves_density = False  # remix: the kicks integrate density_rate (known from a checkpoint's rates too)

    def set_arrays(self, **arrays: np.ndarray) -> None:
        for name, value in arrays.items():
            if name not in self._a:
                raise KeyError(f"unknown particle array {name!r}")
            target = self._a[name]
            value = np.asarray(value, dtype=target.dtype)
            if value.shape != target.shape:
                raise ValueError(f"array {name!r} has shape {value.shape}, expected {target.shape}")
            target[...] = value
            if name == "density":  # an evolved density given (remix initial conditions, a checkpoint)
                self._density_full = target.astype(np.float64)
            if name == "density_rate" and np.any(target != 0):  # a remix run's checkpoint
                self._evolves_density = True

    def get_arrays(self, *names: str) -> dict[str, np.ndarray]:
        return {name: self._a[name].copy() for name in names}

    def sort(self, key_box=None) -> None:
        """Brute force needs no order, no grid and no tree."""

    def build_grid(self, hydro: HydroParams) -> StageStats:
        return StageStats({})

    def build_tree(self, gravity: GravityParams) -> StageStats:
        return StageStats({})

    def set_materials(self, table: MaterialTable) -> None:
        self._materials = table

    def equation_of_state(self, density_floor: float = 0.0) -> StageStats:
        a = self._a
        pressure, sound_speed, u, counts = eos.evaluate(
            self._materials, a["density"], a["internal_energy_predicted"], a["material_id"], density_floor
        )
        a["pressure"][...] = pressure
        a["sound_speed"][...] = sound_speed
        if self._materials.barotropic:
            a["internal_energy"][...] = u
            a["internal_energy_predicted"][...] = u
        return StageStats(dict(zip(EOS_COUNTS, (int(c) for c in counts))))

    def _chunks(self):
        step = max(1, CHUNK_ELEMENTS // self.n)
        for start in range(0, self.n, step):
            yield slice(start, min(start + step, self.n))

    def _separations(self, rows: slice):
        """dx[i, j] = x_i - x_j (nearest image) and r[i, j] for i in rows, all j."""
        x = self._a["position"]
        dx = x[rows, None, :] - x[None, :, :]
        for d in np.flatnonzero(self.periodic_box > 0):
            side = self.real(self.periodic_box[d])
            dx[..., d] -= side * np.round(dx[..., d] / side)
        return dx, np.sqrt(np.einsum("ijk,ijk->ij", dx, dx))

    # -- density -----------------------------------------------------------------------
    def density(self, hydro: HydroParams) -> StageStats:
        a = self._a
        kernel = hydro.kernel
        gamma = self.real(kernel.gamma)
        m = a["mass"]
        iterations = np.zeros(self.n, dtype=np.int64)
        evolved = hydro.scheme == "remix" and self._density_full is not None  # else from the kernel sum
        for rows in self._chunks():
            _, r = self._separations(rows)
            h, iters = self._solve_smoothing_length(kernel, hydro, r, m, m[rows], a["smoothing_length"][rows])
            support = gamma * h
            q = r / support[:, None]
            w = kernel.w(q).astype(self.real)
            q_dw = (q * kernel.dw_dq(q)).astype(self.real)
            sum_w = (m[None, :] * w).sum(axis=1)
            sum_q_dw = (m[None, :] * q_dw).sum(axis=1)
            a["smoothing_length"][rows] = h
            if not evolved:
                a["density"][rows] = sum_w / support**3
            at_bound = ((h >= hydro.h_max) | (h <= hydro.h_min)) & hydro.adaptive
            omega = np.where(at_bound | (not hydro.adaptive), 1.0, -sum_q_dw / (3.0 * sum_w))
            a["grad_h_term"][rows] = omega
            a["neighbour_count"][rows] = (r < support[:, None]).sum(axis=1)
            iterations[rows] = iters
        self.check_support(kernel.gamma * float(a["smoothing_length"].max()))
        if hydro.scheme == "remix":
            a["grad_h_term"][...] = 1.0
            if self._density_full is None:  # the first pass: the evolved density starts as the kernel sum
                self._density_full = a["density"].astype(np.float64)
            self._evolves_density = True
            self._remix = remix.kernel_state(self._pairs, kernel, kernel.gamma, self._state(), hydro.h_max)
        self._velocity_gradients(kernel)
        stats = {"neighbours_mean": float(a["neighbour_count"].mean()), "iterations_mean": float(iterations.mean())}
        if hydro.interface_density:
            stats["interface_particles"] = self._interface_density(hydro)
        return StageStats(stats)

    def _interface_density(self, hydro: HydroParams) -> int:
        """The interface densities (kernels/interface_density.py) in place of the summation
        densities, iterated hydro.interface_iterations times; how many particles have them."""
        a = self._a
        support = self.real(hydro.kernel.gamma) * a["smoothing_length"]
        at_interface = np.zeros(self.n, dtype=bool)
        for _ in range(hydro.interface_iterations):
            corrected = np.empty_like(a["density"])
            for rows in self._chunks():
                _, r = self._separations(rows)
                w = hydro.kernel.w(r / support[rows, None]).astype(self.real)
                corrected[rows], at_interface[rows] = interface_densities(
                    w, a["mass"], a["density"], a["material_id"], rows, support[rows]
                )
            a["density"][...] = corrected
        return int(np.count_nonzero(at_interface))

    def _solve_smoothing_length(self, kernel, hydro: HydroParams, r, m, m_rows, h_guess):
        """Bracketed Newton iteration on sum_j m_j w(r_ij / H) = (gamma eta)^3 m_i, for all
        rows at once (the same iteration as the kernels, written with masks)."""
        real = self.real
        gamma = real(kernel.gamma)
        h = np.clip(h_guess.astype(real), hydro.h_min, hydro.h_max).astype(real)
        iterations = np.ones(len(h), dtype=np.int64)
        if not hydro.adaptive:
            return h, iterations
        target = real((kernel.gamma * hydro.eta) ** 3) * m_rows
        lo = np.full_like(h, hydro.h_min)
        hi = np.full_like(h, hydro.h_max)
        lo_known = np.zeros(len(h), dtype=bool)
        hi_known = np.zeros(len(h), dtype=bool)
        active = np.ones(len(h), dtype=bool)
        last_step = np.full(len(h), np.inf, dtype=real)
        while True:
            q = r[active] / (gamma * h[active])[:, None]
            excess = (m[None, :] * kernel.w(q).astype(real)).sum(axis=1) - target[active]
            q_dw = (m[None, :] * (q * kernel.dw_dq(q)).astype(real)).sum(axis=1)
            idx = np.flatnonzero(active)
            hh = h[idx]
            stuck = ((excess < 0) & (hh >= hydro.h_max)) | ((excess > 0) & (hh <= hydro.h_min))
            over = excess > 0
            hi[idx[over]] = hh[over]
            hi_known[idx[over]] = True
            lo[idx[~over]] = hh[~over]
            lo_known[idx[~over]] = True
            slope = -q_dw / hh
            with np.errstate(divide="ignore", invalid="ignore"):
                newton = np.clip(hh - excess / slope, 0.5 * hh, 2.0 * hh)
            h_new = np.where(slope > 0, newton, np.where(excess < 0, 2.0 * hh, 0.5 * hh)).astype(real)
            l, u = lo[idx], hi[idx]
            bracketed = lo_known[idx] & hi_known[idx]
            converged = (np.abs(h_new - hh) <= hydro.h_tolerance * hh) | (bracketed & (u - l <= hydro.h_tolerance * hh))
            exhausted = iterations[idx] >= hydro.h_max_iterations
            middle = (0.5 * (l + u)).astype(real)
            above, below = h_new >= u, h_new <= l
            slow = bracketed & ~above & ~below & (np.abs(h_new - hh) > 0.5 * last_step[idx])
            h_new = np.where(
                above, np.where(hi_known[idx], middle, u), np.where(below, np.where(lo_known[idx], middle, l), h_new)
            )
            h_new = np.where(slow, middle, h_new).astype(real)
            done = stuck | converged | exhausted
            moving = idx[~done]
            last_step[moving] = np.abs(h_new[~done] - hh[~done])
            h[moving] = h_new[~done]
            iterations[moving] += 1
            active[idx[done]] = False
            if not active.any():
                return h, iterations

    def _velocity_gradients(self, kernel) -> None:
        a = self._a
        gamma = self.real(kernel.gamma)
        support = gamma * a["smoothing_length"]
        m, v = a["mass"], a["velocity_predicted"]
        for rows in self._chunks():
            dx, r = self._separations(rows)
            with np.errstate(divide="ignore", invalid="ignore"):
                q = r / support[rows, None]
                dw_dr = kernel.dw_dq(q).astype(self.real) / support[rows, None] ** 4
                grad = np.where((r > 0)[..., None], (dw_dr / r)[..., None] * dx, 0.0)
            dv = v[rows, None, :] - v[None, :, :]
            div = -np.einsum("j,ijk,ijk->i", m, dv, grad)
            curl = np.einsum("j,ijk->ik", m, np.cross(dv, grad))
            a["velocity_divergence"][rows] = div / a["density"][rows]
            a["velocity_curl"][rows] = np.linalg.norm(curl, axis=1) / a["density"][rows]
            # reach_i = max(H_i, H_j over every j whose support holds i): a gather here
            holds = r < support[None, :]
            self._reach[rows] = np.maximum(support[rows], np.where(holds, support[None, :], 0.0).max(axis=1))

    def _pairs(self):
        """(rows, dx, r) for every row chunk, in float64."""
        for rows in self._chunks():
            dx, r = self._separations(rows)
            yield rows, dx.astype(np.float64), r.astype(np.float64)

    def _state(self) -> dict:
        """The arrays REMIX reads, in float64 (material ids as they are)."""
        names = ("position", "velocity_predicted", "internal_energy_predicted", "density", "mass", "smoothing_length")
        state = {name: self._a[name].astype(np.float64) for name in (*names, "pressure", "sound_speed")}
        state["material_id"] = self._a["material_id"]
        return state

    def _remix_forces(self, hydro: HydroParams) -> StageStats:
        a = self._a
        acceleration, du_dt, drho_dt, signal = remix.forces(
            self._pairs, hydro.kernel, hydro.kernel.gamma, self._state(), self._remix, hydro.eta
        )
        a["acceleration_hydro"][...] = acceleration
        a["internal_energy_rate"][...] = du_dt
        a["density_rate"][...] = drho_dt
        a["signal_speed"][...] = signal
        return StageStats({})

    @staticmethod
    def _evolve_density(rho, change):
        """rho + change, taking at most half of rho (as SWIFT's REMIX kick)."""
        return np.maximum(rho + change, 0.5 * rho)

    def _density_floor(self, density_floor: float) -> np.ndarray:
        """A particle's own term of its kernel sum, m W(0, h) (Backend.kick)."""
        h = self._a["smoothing_length"].astype(np.float64)
        return density_floor * self._a["mass"].astype(np.float64) / h**3

    def _kick_density(self, rho, duration: float, density_floor: float):
        """The evolved density kicked by density_rate over duration, kept above the floor
        (where it holds the density, the rate is zeroed, as SWIFT's REMIX does)."""
        floor = self._density_floor(density_floor)
        kicked = self._evolve_density(rho, duration * self._a["density_rate"])
        held = kicked < floor
        self._a["density_rate"][held] = 0.0
        return np.where(held, floor, kicked)

    # -- forces ------------------------------------------------------------------------
    def sph_forces(self, hydro: HydroParams) -> StageStats:
        if hydro.scheme == "remix":
            return self._remix_forces(hydro)
        a = self._a
        kernel = hydro.kernel
        gamma = self.real(kernel.gamma)
        h, rho, m = a["smoothing_length"], a["density"], a["mass"]
        c, v = a["sound_speed"], a["velocity_predicted"]
        support = gamma * h
        coefficient = a["pressure"] / (a["grad_h_term"] * rho * rho)
        if hydro.balsara:
            div = np.abs(a["velocity_divergence"])
            denominator = div + a["velocity_curl"] + 1e-4 * c / h
            balsara = np.where(denominator > 0, div / np.where(denominator > 0, denominator, 1.0), 0.0)
        else:
            balsara = np.ones(self.n, dtype=self.real)
        for rows in self._chunks():
            dx, r = self._separations(rows)
            pair = (r > 0) & ((r < support[rows, None]) | (r < support[None, :]))
            with np.errstate(divide="ignore", invalid="ignore"):
                dw_i = kernel.dw_dq(r / support[rows, None]).astype(self.real) / support[rows, None] ** 4
                dw_j = kernel.dw_dq(r / support[None, :]).astype(self.real) / support[None, :] ** 4
                unit = np.where(pair[..., None], dx / r[..., None], 0.0)
            dw_i = np.where(pair, dw_i, 0.0)
            dw_j = np.where(pair, dw_j, 0.0)
            w = np.einsum("ijk,ijk->ij", v[rows, None, :] - v[None, :, :], unit)
            h_ij = 0.5 * (h[rows, None] + h[None, :])
            mu = np.where(w < 0, h_ij * w * r / (r * r + 0.01 * h_ij * h_ij), 0.0)
            c_ij = 0.5 * (c[rows, None] + c[None, :])
            visc = (-hydro.viscosity_alpha * c_ij * mu + hydro.viscosity_beta * mu * mu) / (
                0.5 * (rho[rows, None] + rho[None, :])
            )
            visc *= 0.5 * (balsara[rows, None] + balsara[None, :])
            if hydro.viscosity_switch:
                alpha = a["alpha_viscosity"]
                visc *= 0.5 * (alpha[rows, None] + alpha[None, :]) / hydro.viscosity_alpha
            mean_dw = 0.5 * (dw_i + dw_j)
            radial = m[None, :] * (coefficient[rows, None] * dw_i + coefficient[None, :] * dw_j + visc * mean_dw)
            a["acceleration_hydro"][rows] = -np.einsum("ij,ijk->ik", radial, unit)
            du = m[None, :] * (coefficient[rows, None] * w * dw_i + 0.5 * visc * w * mean_dw)
            if hydro.conduction:
                du += self._conduction(hydro, rows, r, w, dw_i, dw_j, pair)
            a["internal_energy_rate"][rows] = du.sum(axis=1)
            v_sig = np.where(pair, c[rows, None] + c[None, :] - 3.0 * np.minimum(w, 0.0), 0.0)
            a["signal_speed"][rows] = np.maximum(2.0 * c[rows], v_sig.max(axis=1))
        return StageStats({})

    def _conduction(self, hydro: HydroParams, rows: slice, r, w, dw_i, dw_j, pair):
        """The conduction terms m_j D_ij of du_i/dt (see kernels/taichi/sph.py); with them,
        del^2 u and the neighbours' largest alpha_viscosity for the next update_switches."""
        a = self._a
        rho, m, u, omega = a["density"], a["mass"], a["internal_energy_predicted"], a["grad_h_term"]
        weight = np.maximum(a["pressure"], 0.0)
        alpha = a["alpha_conduction"]
        weight_sum = weight[rows, None] + weight[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            weighted = (weight[rows, None] * alpha[rows, None] + weight[None, :] * alpha[None, :]) / weight_sum
            alpha_pair = np.where(weight_sum > 0, weighted, 0.5 * (alpha[rows, None] + alpha[None, :]))
            pressure_jump = np.abs(a["pressure"][rows, None] - a["pressure"][None, :])
            v_diff = 0.5 * (np.sqrt(2.0 * pressure_jump / (rho[rows, None] + rho[None, :])) + np.abs(w))
            same = a["material_id"][rows, None] == a["material_id"][None, :]  # one material only
            du_pair = np.where(same, u[rows, None] - u[None, :], 0.0)
            gradient = dw_i / (omega[rows, None] * rho[rows, None]) + dw_j / (omega[None, :] * rho[None, :])
            terms = np.where(pair, m[None, :] * alpha_pair * v_diff * du_pair * gradient, 0.0)
            laplacian = np.where(pair, 2.0 * m[None, :] * du_pair * dw_i / (rho[None, :] * r), 0.0)
        a["internal_energy_laplacian"][rows] = laplacian.sum(axis=1)
        neighbour_alpha = np.where(pair, a["alpha_viscosity"][None, :], 0.0).max(axis=1)
        a["alpha_viscosity_neighbour_max"][rows] = np.maximum(a["alpha_viscosity"][rows], neighbour_alpha)
        return terms

    # -- gravity -----------------------------------------------------------------------
    def gravity(self, gravity: GravityParams) -> StageStats:
        a = self._a
        m = a["mass"]
        support = SOFTENING_SUPPORT * gravity.softening
        for rows in self._chunks():
            dx, r = self._separations(rows)  # x_i - x_j
            factor, phi = softened_kernel(r, support)
            local = np.arange(rows.stop - rows.start)
            factor[local, rows.start + local] = 0.0  # no self-interaction
            phi[local, rows.start + local] = 0.0
            a["acceleration_gravity"][rows] = -gravity.constant * np.einsum("ij,ijk->ik", factor * m[None, :], dx)
            a["potential"][rows] = gravity.constant * (phi @ m)
        return StageStats({"interactions_mean": float(self.n - 1)})

    def external(self, external: ExternalParams) -> None:
        a = self._a
        a["acceleration_external"][...] = (
            -external.linear_force * a["position"] - external.damping * a["velocity_predicted"]
        )
        if external.slab_gravity != 0.0:
            pull, potential = slab_field(
                a["position"][:, 1], external.slab_gravity, external.slab_plane, float(self.periodic_box[1])
            )
            a["acceleration_external"][:, 1] += pull
            a["potential"][...] = potential

    def max_timestep(self, *, cfl, acceleration_factor, hydro, softening, kernel_gamma=1.0) -> float:
        steps = particle_timesteps(
            self._a,
            cfl=cfl,
            acceleration_factor=acceleration_factor,
            hydro=hydro,
            softening=softening,
            kernel_gamma=kernel_gamma,
        )
        return float(steps.min())

    def _total_acceleration(self):
        a = self._a
        return a["acceleration_hydro"] + a["acceleration_gravity"] + a["acceleration_external"]

    def kick(self, dt: float, evolve_internal_energy: bool, density_floor: float = 0.0) -> None:
        a = self._a
        a["velocity"] += 0.5 * dt * self._total_acceleration()
        a["velocity_predicted"][...] = a["velocity"]
        if self._evolves_density:
            self._density_full = self._kick_density(self._density_full, 0.5 * dt, density_floor)
            a["density"][...] = self._density_full
        if evolve_internal_energy:
            a["internal_energy"] += limited_change(a["internal_energy"], 0.5 * dt * a["internal_energy_rate"])
            a["internal_energy_predicted"][...] = a["internal_energy"]

    def kick_drift(self, dt, evolve_internal_energy, predict_smoothing_length=False, density_floor=0.0) -> None:
        a = self._a
        acc = self._total_acceleration()
        a["velocity"] += 0.5 * dt * acc
        a["position"] += dt * a["velocity"]
        for d in np.flatnonzero(self.periodic_box > 0):
            side = self.real(self.periodic_box[d])
            a["position"][:, d] -= side * np.floor(a["position"][:, d] / side)
        a["velocity_predicted"][...] = a["velocity"] + 0.5 * dt * acc
        if evolve_internal_energy:
            change = 0.5 * dt * a["internal_energy_rate"]
            a["internal_energy"] += limited_change(a["internal_energy"], change)
            a["internal_energy_predicted"][...] = a["internal_energy"] + limited_change(a["internal_energy"], change)
        if self._evolves_density:  # kicked with the h of the kick, predicted above the floor of the predicted h
            self._density_full = self._kick_density(self._density_full, 0.5 * dt, density_floor)
        if predict_smoothing_length:
            a["smoothing_length"] *= np.exp(a["velocity_divergence"] * dt / 3.0).astype(self.real)
        if self._evolves_density:
            predicted = self._evolve_density(self._density_full, 0.5 * dt * a["density_rate"])
            a["density"][...] = np.maximum(predicted, self._density_floor(density_floor))


def softened_kernel(r: np.ndarray, support: float):
    """GADGET-2 spline softening: force factor f (acceleration = -G m f dx, dx = x_i - x_j)
    and potential phi (times G m), Newtonian beyond support; finite at r = 0 when softened,
    zero there when not."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = np.where(r > 0, 1.0 / r, 0.0)
    factor = inverse**3
    phi = -inverse
    if support > 0:
        near = r < support
        u = r[near] / support
        inner = u < 0.5
        f_in = 10.666666666667 + u * u * (32.0 * u - 38.4)
        p_in = -2.8 + u * u * (5.333333333333 + u * u * (6.4 * u - 9.6))
        with np.errstate(divide="ignore", invalid="ignore"):
            f_out = 21.333333333333 - 48.0 * u + 38.4 * u * u - 10.666666666667 * u**3 - 0.066666666667 / u**3
            p_out = -3.2 + 0.066666666667 / u + u * u * (10.666666666667 + u * (-16.0 + u * (9.6 - 2.133333333333 * u)))
        factor[near] = np.where(inner, f_in, f_out) / support**3
        phi[near] = np.where(inner, p_in, p_out) / support
    return factor, phi
