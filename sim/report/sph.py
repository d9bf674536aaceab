"""The SPH sweep: smoothing kernel x resolution eta on a static n = 1 polytrope, against
its Lane-Emden density and the hydrostatic acceleration the pressure force must supply."""

from __future__ import annotations

import numpy as np

from kernels import create_backend
from kernels.smoothing_kernels import KERNEL_NAMES

from ..initial_conditions import PolytropeProfile, polytrope_body
from ..params import hydro_params
from .runs import timed
from .tables import Row


def sph_sweep(n: int, backend: str, precision: str, log) -> list[Row]:
    """A static n = 1 polytrope (G = M = R = 1): density against Lane-Emden and the SPH
    pressure acceleration against G M(r) / r^2 outward, inside 0.8 R."""
    from ..eos import IdealGas

    profile = PolytropeProfile(1.0, 1.0, 1.0, 1.0)
    rows = []
    for kernel in KERNEL_NAMES:
        for eta in (1.0, 1.2348, 1.5):
            rng = np.random.default_rng(3)
            eos = IdealGas(2.0)
            position, mass, u, h, _ = polytrope_body(n, profile, eos, eta, "lattice", rng)
            b = create_backend(backend, n, precision=precision)
            b.set_arrays(
                position=position,
                velocity=np.zeros((n, 3)),
                velocity_predicted=np.zeros((n, 3)),
                mass=mass,
                internal_energy=u,
                internal_energy_predicted=u,
                smoothing_length=h,
                id=np.arange(n),
            )
            hydro = hydro_params(kernel=kernel, eta=eta, h_max=1.0)

            def evaluate():
                b.sort()
                b.build_grid(hydro)
                b.density(hydro)
                a = b.get_arrays("density", "internal_energy_predicted")
                p, c = eos.pressure_sound_speed(a["density"], a["internal_energy_predicted"])
                b.set_arrays(pressure=p, sound_speed=c)
                return b.sph_forces(hydro)

            evaluate()
            _, seconds = timed(evaluate, repeats=2)
            out = b.get_arrays("position", "density", "acceleration_hydro", "neighbour_count")
            r = np.linalg.norm(out["position"], axis=1)
            inner = r < 0.8
            rho_exact = profile.density(r)
            density_error = float(np.sum(np.abs(out["density"] - rho_exact)[inner]) / np.sum(rho_exact[inner]))
            g = profile.enclosed_mass_fraction(r) / np.maximum(r, 1e-12) ** 2
            wanted = g[:, None] * out["position"] / np.maximum(r, 1e-12)[:, None]
            acc_error = float(
                np.sqrt(
                    np.mean(np.sum((out["acceleration_hydro"] - wanted)[inner] ** 2, axis=1)) / np.mean(g[inner] ** 2)
                )
            )
            name = f"{kernel} eta={eta}"
            rows.append(
                Row(
                    "sph",
                    name,
                    density_error,
                    seconds,
                    {"acceleration": acc_error, "neighbours": float(out["neighbour_count"].mean())},
                )
            )
            log(f"sph: {name}: density L1 {density_error:.3e}, acceleration {acc_error:.3e} in {seconds:.3f} s")
    return rows
