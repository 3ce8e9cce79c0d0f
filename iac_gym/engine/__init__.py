"""The trial engine: the compiled closed loop, its data layout and its on-disk cache.

- ``layout``: option indices, statuses and record types (imports without compiling anything);
- ``cache``: ``jit``, numba's ``njit`` with the package's checked on-disk cache;
- ``kernel``: the compiled trial, shared by every system (the system's ``affine_terms`` is passed
  in as a first-class function).
"""
