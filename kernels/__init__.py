"""Compute backends.  Each is one sub-package implementing :class:`kernels.interface.Backend`;
adding one is a new folder plus one line in BACKENDS."""

from __future__ import annotations

import importlib

from .interface import Backend

# name -> "module:class"; imported on first use (Taichi and Warp are slow to import)
BACKENDS = {
    "taichi": "kernels.taichi:TaichiBackend",
    "warp": "kernels.warp:WarpBackend",
    "reference": "kernels.reference:ReferenceBackend",
}


def backend_class(name: str) -> type[Backend]:
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; available: {', '.join(BACKENDS)}")
    module_name, class_name = BACKENDS[name].split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise RuntimeError(f"backend {name!r} is not available here ({error})") from error
    return getattr(module, class_name)


def available_backends() -> list[str]:
    """Backends that import on this machine."""
    names = []
    for name in BACKENDS:
        try:
            backend_class(name)
        except RuntimeError:
            continue
        names.append(name)
    return names


def create_backend(
    name: str, n: int, *, precision: str = "f64", device: str = "cpu", threads: int = 0, periodic_box=None
) -> Backend:
    """A new backend for n particles; raises ValueError/RuntimeError naming what is available."""
    return backend_class(name)(n, precision=precision, device=device, threads=threads, periodic_box=periodic_box)
