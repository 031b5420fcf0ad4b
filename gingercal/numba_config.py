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

#: Keyword arguments for functions that allocate arrays (NumPy constructors, array results):
#: ``@njit(**NJIT_ALLOC)``.  Everything else uses :data:`NJIT`.
NJIT_ALLOC: dict = {"cache": CACHE, "fastmath": FASTMATH, "nogil": True, "error_model": "numpy"}

#: Keyword arguments for kernels over arrays they are given: ``@njit(**NJIT)``.  ``_nrt=False``
#: (Numba's target option "nrt" off) compiles them without the runtime's reference counts: an array
#: passed to an inlined helper (``inline="always"``) otherwise costs an atomic increment and decrement
#: per call wherever Numba's pruning pass gives up (loops, early returns), and in the serial
#: integrator that was half its time (a settled S2 pile of 2000 spheres: 186 -> 88 us a call;
#: docs/engine.md, Session 16).  Such a function cannot allocate: a NumPy constructor in it fails to
#: compile (a TypingError: Numba has no np.zeros without its runtime), which keeps the step loop
#: free of allocation.
NJIT: dict = dict(NJIT_ALLOC, _nrt=False)

#: Keyword arguments for parallel kernels: ``@njit(**NJIT_PARALLEL)`` (no reference counts either).
NJIT_PARALLEL: dict = dict(NJIT, parallel=True)

# The threading layer of the parallel kernels: OpenMP before TBB (Numba's own order is TBB first).
# Measured on the 2-core machine (settled S2 pile, N = 2000, kernels timed one by one, 2026-12-17):
# under OpenMP the pair kernel ran 1.4x and the integrator 1.5x faster on two threads than serial,
# under TBB 0.84x and 1.0x, slower than one thread.  Set NUMBA_THREADING_LAYER or
# NUMBA_THREADING_LAYER_PRIORITY to choose otherwise; the environment variable is set too, as
# Numba re-reads its configuration from the environment.
if "NUMBA_THREADING_LAYER" not in os.environ and "NUMBA_THREADING_LAYER_PRIORITY" not in os.environ:
    os.environ["NUMBA_THREADING_LAYER_PRIORITY"] = "omp tbb workqueue"
    from numba.core import config as _config

    _config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]
