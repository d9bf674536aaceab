"""Several MPI ranks as one backend: each rank runs a local backend (taichi, warp, ...), and
the classes here share the work between the ranks behind the interface of
:class:`kernels.interface.Backend`, so that the simulator in ``sim/`` runs unchanged.

    decomposed.DomainDecomposition
                                each rank owns the particles of one Morton domain, imports
                                the SPH halo of its cells and its locally essential tree
                                (let.py), and evaluates its own particles: one process's
                                run bit for bit (run.decomposition = domains, the default)
    replicated.ReplicatedData   the seed paper's scheme: every rank holds every particle,
                                builds the whole grid and tree, and evaluates the densities,
                                forces and gravity of its own share of the particles, which
                                the ranks then exchange (Allgatherv)

The communicator is an mpi4py one (``sim.parallel`` finds it); nothing here imports mpi4py,
so the package costs nothing in one process.
"""

from .decomposed import DomainDecomposition
from .replicated import ReplicatedData

__all__ = ["DomainDecomposition", "ReplicatedData"]
