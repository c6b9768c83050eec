"""Numba kernels: arrays and scalars in, arrays and scalars out; no config objects, no I/O."""
