"""The one place where the Numba compilation flags of every kernel are set.

Kernels import :data:`NJIT` / :data:`NJIT_PARALLEL` from here instead of spelling
flags themselves.  ``GINGERCAL_NUMBA_FASTMATH=0`` turns fastmath off (it is off by
default: reductions must be deterministic and IEEE-faithful for bit-identical
restarts).

``error_model="numpy"``: a float division by zero gives inf / NaN (which the stepping loop
reports as an unstable run) instead of raising ZeroDivisionError.  The raise path that the
Python model puts after every division keeps Numba from pruning the reference counts of
arrays passed into inlined helpers; with it a one-clump step cost ~1.7x more
(benchmarks/single_piece.py).
"""

from __future__ import annotations

import os

FASTMATH: bool = os.environ.get("GINGERCAL_NUMBA_FASTMATH", "0") == "1"
CACHE: bool = os.environ.get("GINGERCAL_NUMBA_CACHE", "1") != "0"

#: Keyword arguments for serial kernels: ``@njit(**NJIT)``.
NJIT: dict = {"cache": CACHE, "fastmath": FASTMATH, "nogil": True, "error_model": "numpy"}

#: Keyword arguments for parallel kernels: ``@njit(**NJIT_PARALLEL)``.
NJIT_PARALLEL: dict = {"cache": CACHE, "fastmath": FASTMATH, "nogil": True, "error_model": "numpy", "parallel": True}
