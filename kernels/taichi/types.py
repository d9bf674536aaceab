"""Kernel argument types.  Reals and Vectors take the runtime's precision (default_fp)."""

import taichi as ti

Reals = ti.types.ndarray(ndim=1)
Vectors = ti.types.ndarray(dtype=ti.math.vec3, ndim=1)
Matrices = ti.types.ndarray(dtype=ti.math.mat3, ndim=1)
Ints = ti.types.ndarray(dtype=ti.i32, ndim=1)
Ranges = ti.types.ndarray(dtype=ti.math.ivec2, ndim=1)
PairList = ti.types.ndarray(dtype=ti.math.ivec2, ndim=1)  # (j, i) pairs
Keys = ti.types.ndarray(dtype=ti.u64, ndim=1)
Doubles = ti.types.ndarray(dtype=ti.f64, ndim=1)
Offsets = ti.types.ndarray(dtype=ti.i64, ndim=1)


def packed(pack_type, owner, **members):
    """pack_type(**members), one pack per type and owner (the object whose arrays it holds,
    which keeps it), made once and then updated member by member: building an argument pack
    costs more Python than many of the kernels it feeds take at 1e4 particles (RESULTS.md,
    "planetsim against SWIFT"), and a sort swaps the owner's arrays with scratch ones at
    every step, so a pack per set of arrays would be rebuilt every time.  Arrays are compared by
    identity, numbers by value.  A pack is valid until the owner's next call for that
    type."""
    packs = owner.__dict__.setdefault("_argument_packs", {})
    pack = packs.get(id(pack_type))
    if pack is None:
        pack = packs[id(pack_type)] = pack_type(**members)
        return pack
    for name, value in members.items():
        current = pack[name]
        if current is value or (isinstance(value, (int, float)) and type(current) is type(value) and current == value):
            continue
        pack[name] = value
    return pack
