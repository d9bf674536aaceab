"""Runs on several processes with MPI (mpi4py): which rank this process is, and how a
failure ends the whole job.

``mpiexec -n P planetsim run SCENE --out DIR`` runs one process per rank (the ``[mpi]``
extra installs mpi4py and the MPICH wheel, which puts ``mpiexec`` in the virtual
environment; a site MPI works the same).  Launched in one process, or by a launcher for
one, nothing here imports mpi4py and the run is the plain one.

Under MPI every rank builds the same scene, with the same seed, and runs the same
Simulation on a ``kernels.mpi`` backend that shares the work out; rank 0 alone writes the
run directory (recording, statistics, snapshots, checkpoints) and the log.

Failures, so that no rank is left waiting for another:

* collective ones, which every rank meets at the same point because they follow from the
  scene or from numbers all ranks hold alike (a bad scene key, a step that fails its
  checks, a collapsed time step, the energy guard): rank 0 reports them, in one line, and
  every rank exits with the same code, as one process would;
* any other exception, met by one rank alone: that rank prints one line naming itself and
  the reason, and aborts the job (MPI_Abort), which stops every rank.
"""

from __future__ import annotations

import hashlib
import os
import sys
from dataclasses import dataclass
from functools import cache

import numpy as np

from .interrupts import Interrupted

# Set by the launchers for every process they start: MPICH and Intel MPI (Hydra), Open MPI,
# PMIx (srun --mpi=pmix), MVAPICH.  Without one of them this is a single process.
LAUNCHER_SIZE_VARIABLES = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "PMIX_SIZE", "MV2_COMM_WORLD_SIZE")


@dataclass(frozen=True)
class World:
    """The processes of this run: ``comm`` is mpi4py's COMM_WORLD (None in one process)."""

    comm: object | None = None
    rank: int = 0
    size: int = 1
    ranks_on_node: int = 1

    @property
    def is_root(self) -> bool:
        return self.rank == 0

    def threads(self, requested: int) -> int:
        """The CPU threads for this rank's kernels: run.threads, or for 0 this node's cores
        divided among its ranks (0 in one process: the backend takes every core)."""
        if requested > 0 or self.size == 1:
            return requested
        return max(1, len(os.sched_getaffinity(0)) // self.ranks_on_node)

    def describe(self) -> str:
        return f"rank {self.rank} of {self.size}"


def launched_size() -> int:
    """How many processes the launcher says it started (1 without a launcher)."""
    for name in LAUNCHER_SIZE_VARIABLES:
        value = os.environ.get(name, "")
        if value.isdigit():
            return int(value)
    return 1


@cache
def world() -> World:
    """This process's place in the run.  RuntimeError if a launcher started several
    processes but mpi4py is not installed (each would run, and write, the whole run)."""
    launched = launched_size()
    if launched <= 1:
        return World()
    try:
        from mpi4py import MPI
    except ImportError:
        raise RuntimeError(
            f"launched as one of {launched} MPI processes but mpi4py is not installed: "
            'pip install -e ".[mpi]" (or run one process)'
        ) from None
    comm = MPI.COMM_WORLD
    if comm.Get_size() == 1:
        return World()
    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    ranks_on_node = node.Get_size()
    node.Free()
    return World(comm, comm.Get_rank(), comm.Get_size(), ranks_on_node)


def fail(message: str, code: int) -> int:
    """Report an error and return its exit code; under MPI, rank 0 reports an error that
    every rank meets."""
    if world().is_root:
        print(f"planetsim: error: {message}", file=sys.stderr)
    return code


def abort_on_failure(main):
    """main() on this rank, whose collective failures it returns as exit codes.  Any
    exception that escapes it (but SystemExit) is a failure of this rank alone: print one
    line naming the rank and the reason, and abort every rank of the job.  In one process,
    main() as it is."""
    w = world()
    if w.size == 1:
        return main()
    try:
        return main()
    except SystemExit:
        raise
    except Interrupted as error:  # during set-up, where the ranks may wait on each other
        if w.is_root:
            print(f"planetsim: error: {error}", file=sys.stderr, flush=True)
        w.comm.Abort(error.exit_code)
        raise
    except BaseException as error:  # noqa: BLE001 - any failure must end every rank
        reason = str(error).splitlines()[0] if str(error) else ""
        print(f"planetsim: error: {w.describe()} failed: {type(error).__name__}: {reason}", file=sys.stderr, flush=True)
        w.comm.Abort(1)
        raise  # not reached: Abort ends this process too


def check_same_on_every_rank(what: str, *arrays) -> None:
    """RuntimeError unless every rank holds the same bytes in arrays (the replicated state
    built independently on each rank, from the same scene and seed)."""
    w = world()
    if w.size == 1:
        return
    digest = hashlib.sha256()
    for values in arrays:
        digest.update(memoryview(np.ascontiguousarray(values)).cast("B"))
    digests = w.comm.allgather(digest.hexdigest())
    differing = [rank for rank, d in enumerate(digests) if d != digests[0]]
    if differing:
        raise RuntimeError(f"{what} differ between rank 0 and rank {differing[0]}: the ranks must build the same state")
