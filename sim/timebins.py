"""Individual (block) time steps: each particle on a power-of-two fraction of the big step.

The scheme of GADGET-2 and SWIFT.  A big step of length ``span`` begins and ends with every
particle synchronised (outputs, checkpoints and the conservation checks happen only there),
and is cut into TICKS ticks.  Each particle's step is a power of two ticks long and begins on
a multiple of its length, so that every step ends on the big step's end.  Each step is a
kick-drift-kick leapfrog of its own:

* at its beginning, the opening kick: v += a L/2, u += du/dt L/2, with the a and du/dt of the
  particle's last force evaluation;
* at every sub-step (the next tick on which some step ends) every particle drifts,
  x += v dt, and is predicted to the new time: v~ = v + a (t - t_mid), u~ = u + du/dt
  (t - t_mid) (t_mid: the middle of its step), h *= exp(div v dt / 3), rho *= exp(-div v dt)
  (SWIFT's drift of the particles that are not active);
* at its end the particle is *active*: its density, forces and gravity are evaluated, with
  its neighbours at their drifted and predicted values, then the closing kick
  v += a_new L/2, u += du/dt_new L/2;
* then its next step: the largest power of two ticks within its own criterion
  (kernels.host_steps.particle_timesteps), at most twice its last, on which the current tick
  is aligned.

The time-step limiter (Saitoh & Makino 2009; Durier & Dalla Vecchia 2012): no particle's step
is longer than ``limiter`` times the shortest step among the particles inside its support
(Backend.neighbour_min).  A particle whose new step would be longer takes the allowed one; a
particle in the middle of a longer step is woken: its step now ends at the next tick aligned
on the allowed length, and the part of its opening kick beyond that end is taken back.

The steps are kept here, in particle-id order (the backend's order changes at every sort);
they start afresh at every big step, so a checkpoint (always at a synchronised time) needs
nothing of them and a resumed run goes on bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kernels.arrays import ACTIVE_STAGE_OUTPUTS, TIMESTEP_ARRAYS
from kernels.host_steps import particle_timesteps

from .guards import SimulationError

DEPTH = 24
TICKS = 1 << DEPTH
"""Ticks per big step: the shortest step a particle may take is span / TICKS."""

ROUNDING_SLACK = 1e-9
"""A step within this fraction above a power of two of ticks takes that power: the particle
that sets the span takes the whole span, whichever backend's rounding computed the two."""


@dataclass(frozen=True)
class BigStep:
    """What a big step did: the sub-steps it took and the particle updates (the active
    particles of each sub-step, summed)."""

    substeps: int
    updates: int
    woken: int  # particles whose step the limiter cut short


def power_of_two_floor(x: np.ndarray) -> np.ndarray:
    """The largest power of two <= x (int64), for x >= 1."""
    exponent = np.floor(np.log2(np.asarray(x, dtype=np.float64))).astype(np.int64)
    value = np.left_shift(np.int64(1), np.clip(exponent, 0, 62))
    # log2 rounds: correct by one where the power is above x, or its double still below
    value = np.where(value > x, value >> 1, value)
    return np.where(2 * value <= x, 2 * value, value)


def big_step_span(own_dt: np.ndarray, dt_max: float, bins: int) -> float:
    """The length of the next big step: the shortest particle step times the largest power
    of two that keeps it within the longest, at most 2**(bins - 1) (so that outputs, which
    wait for synchronised times, stay as frequent as the fastest particles allow), and at
    most dt_max.  The shortest step is then a whole bin, not rounded down to one: the
    sub-steps are as long as the global steps would be.  Particles with no criterion (inf)
    do not count; none left: dt_max."""
    finite = own_dt[np.isfinite(own_dt)]
    if finite.size == 0:
        return dt_max
    shortest = float(finite.min())
    doublings = int(np.floor(np.log2(float(finite.max()) / shortest) * (1.0 + ROUNDING_SLACK)))
    return float(min(dt_max, shortest * 2.0 ** min(bins - 1, doublings)))


def aligned_lengths(wanted_ticks: np.ndarray, now: int, previous: np.ndarray | None) -> np.ndarray:
    """Step lengths in ticks starting at tick ``now``: the largest power of two within
    wanted_ticks, at most twice the previous length (None at a big step's start), that
    divides now (so that the step ends on the big step's end)."""
    length = power_of_two_floor(np.minimum(wanted_ticks * (1.0 + ROUNDING_SLACK), TICKS))
    if previous is not None:
        length = np.minimum(length, 2 * previous)
    if now:
        length = np.minimum(length, now & -now)  # the largest power of two dividing now
    return length


class BlockSteps:
    """Runs big steps of a Simulation (sim.simulation) on individual time steps."""

    def __init__(self, simulation, limiter: int):
        self.simulation = simulation
        self.limiter = limiter
        self.begin = np.zeros(simulation.n, dtype=np.int64)  # in id order
        self.end = np.zeros(simulation.n, dtype=np.int64)
        self.woken = 0  # particles woken by the limiter in the current big step

    # -- the particles' own steps -------------------------------------------------------
    def own_timesteps(self) -> np.ndarray:
        """Each particle's own time step now (backend order), from the last force evaluation."""
        s = self.simulation
        ts = s.scene.timestep
        arrays = s.backend.get_arrays(*TIMESTEP_ARRAYS)
        return particle_timesteps(
            arrays,
            cfl=ts.cfl,
            acceleration_factor=ts.acceleration_factor,
            hydro=s.hydro is not None,
            softening=s.gravity.softening if s.gravity else 0.0,
            kernel_gamma=s.kernel_gamma,
        )

    def _ids(self) -> np.ndarray:
        return self.simulation.backend.get_arrays("id")["id"].astype(np.int64)

    # -- one big step --------------------------------------------------------------------
    def run(self, span: float) -> BigStep:
        """Advance every particle by span, each on its own steps, and end synchronised with
        the forces of every particle evaluated at the end."""
        s = self.simulation
        tick = span / TICKS
        self.woken = 0
        if s.hydro:  # the limiter's neighbours: the grid of the particles as they are now
            s._timed("sort", s.backend.sort)
            s._timed("grid", s.backend.build_grid, s.hydro)
        ids = self._ids()
        own = self.own_timesteps()
        self._check_collapse(own, tick)
        length = aligned_lengths(own / tick, 0, None)
        self.begin[ids] = 0
        starting = np.ones(s.n, dtype=bool)
        length = self._limit(starting, length, 0, tick, ids)
        self.end[ids] = length
        self._kick(ids, starting, tick, opening=True)
        now = 0
        substeps = updates = 0
        while True:
            following = int(self.end.min())
            self._drift(ids, now, following, tick)
            now = following
            state = {}

            def mark_active():
                state["ids"] = order = self._ids()
                state["active"] = active = self.end[order] == now
                s.backend.set_arrays(active=active.astype(np.int32))
                return active

            s._evaluate_forces(0.0, mark_active)
            ids, active = state["ids"], state["active"]
            self._kick(ids, active, tick, opening=False)
            if s.scene.hydro.internal_energy_floor > 0 and s.hydro:
                s._apply_internal_energy_floor()
            substeps += 1
            updates += int(active.sum())
            if now == TICKS:
                return BigStep(substeps, updates, self.woken)
            own = self.own_timesteps()[active]
            self._check_collapse(own, tick)
            previous = (self.end - self.begin)[ids[active]]
            wanted = np.zeros(s.n, dtype=np.int64)
            wanted[active] = aligned_lengths(own / tick, now, previous)
            self.begin[ids[active]] = now
            length = self._limit(active, wanted, now, tick, ids)
            self.end[ids[active]] = now + length[active]
            self._kick(ids, active, tick, opening=True)

    def _check_collapse(self, own: np.ndarray, tick: float) -> None:
        """SimulationError if a particle's own step is below timestep.dt_min, or below one
        tick (tick 0: the first check alone)."""
        s = self.simulation
        shortest = float(own.min()) if own.size else np.inf
        if shortest < s.scene.timestep.dt_min:
            raise SimulationError(
                f"step {s.step_count}: a particle's time step collapsed to {shortest:.3e}, "
                f"below timestep.dt_min = {s.scene.timestep.dt_min:g}"
            )
        if shortest < tick:
            raise SimulationError(
                f"step {s.step_count}: a particle's time step {shortest:.3e} is below 2^-{DEPTH} of the big step "
                f"({tick * TICKS:.3e}); lower timestep.bins or set timestep.dt_max"
            )

    def _limit(self, choosing: np.ndarray, length: np.ndarray, now: int, tick: float, ids: np.ndarray) -> np.ndarray:
        """The limiter, at tick now: the choosing particles (backend order) take at most
        limiter times the shortest step around them; the others are woken if theirs is
        longer.  Returns the lengths of the choosing particles (others: unchanged)."""
        s = self.simulation
        if not s.hydro or self.limiter <= 0:
            return length
        current = np.where(choosing, length, (self.end - self.begin)[ids])
        # a step at most limiter times the shortest of all cannot be cut: those are not searched
        unlimited = self.limiter * int(current.min())
        least = s.backend.neighbour_min(current.astype(np.int32), s.kernel_gamma, min(unlimited, TICKS))
        allowed = self.limiter * least.astype(np.int64)
        length = np.where(choosing, np.minimum(length, power_of_two_floor(allowed)), length)
        sleeping = ~choosing & (current > allowed)
        woken = 0
        if sleeping.any():
            which = ids[sleeping]
            step = power_of_two_floor(allowed[sleeping])
            woken_end = np.minimum((now // step + 1) * step, self.end[which])
            woken = int(np.count_nonzero(woken_end < self.end[which]))
            self._take_back(sleeping, self.end[which] - woken_end, tick)
            self.end[which] = woken_end
        self.woken += woken
        return length

    # -- the elementwise parts: kicks, drift, prediction ----------------------------------
    def _kick(self, ids: np.ndarray, which: np.ndarray, tick: float, opening: bool) -> None:
        """Half kicks of the particles ``which`` (backend order) over half their step: the
        opening kick (a from the last evaluation) or the closing one (a just evaluated, and
        the predicted values set to the kicked ones)."""
        self._add_kick(which, 0.5 * tick * (self.end - self.begin)[ids[which]], closing=not opening)

    def _take_back(self, which: np.ndarray, ticks: np.ndarray, tick: float) -> None:
        """Remove a half kick of ``ticks`` from the particles ``which`` (woken early)."""
        self._add_kick(which, -0.5 * tick * ticks, closing=False)

    def _add_kick(self, which: np.ndarray, duration: np.ndarray, closing: bool) -> None:
        """v += a duration and u += du/dt duration for the particles ``which`` (backend
        order); closing: their predicted v and u set to the kicked ones."""
        s = self.simulation
        full = np.zeros(s.n)
        full[which] = duration
        s.backend.kick_particles(which.astype(np.int32), full, closing, s.evolves_internal_energy)

    def _drift(self, ids: np.ndarray, now: int, following: int, tick: float) -> None:
        """Every particle from tick now to tick following: positions drift on v, the
        velocity and internal energy are predicted to the new time, h and rho follow div v."""
        s = self.simulation
        offset = tick * (following - 0.5 * (self.begin + self.end)[ids])
        adaptive = s.hydro is not None and s.hydro.adaptive
        s.backend.drift_particles(
            (following - now) * tick, offset, s.evolves_internal_energy, s.hydro is not None, adaptive
        )


def keep_inactive(backend, stage: str, active: np.ndarray, call, *args):
    """Run a stage of ACTIVE_STAGE_OUTPUTS so that only the active particles take its new
    values.  A backend that names the stage in Backend.active_stages runs it with
    active_only=True and leaves the others' values as they were; otherwise the stage runs
    for every particle and the others' values are restored after it."""
    if active.all():
        return call(*args)
    if stage in backend.active_stages:
        return call(*args, active_only=True)
    names = ACTIVE_STAGE_OUTPUTS[stage]
    before = backend.get_arrays(*names)
    result = call(*args)
    after = backend.get_arrays(*names)
    backend.set_arrays(
        **{
            name: np.where(active[:, None] if after[name].ndim == 2 else active, after[name], before[name])
            for name in names
        }
    )
    return result
