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
