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

# -- vectorised kernels --------------------------------------------------------------------------------
# LLVM's loop vectoriser turns a kernel's loop into SIMD code (AVX-512 / AVX2 where the CPU has them)
# only when it can prove that the loop's stores do not feed its loads.  What stands in its way in Numba
# code, and how the kernels written to vectorise (integrate.kick_drift_place_spheres,
# forces.sphere_pairs_chunk) avoid it (docs/engine.md, session 21):
# 1. a signed index from an arbitrary start may be negative, and Numba's negative-index wraparound makes
#    the address a select: those kernels index with uint64 (no wraparound) into flat views of the arrays;
# 2. a 2-D array's row stride is a run-time value, so a[i, 1] may be a[i + 1, 0]: they use flat views,
#    where the stride is a literal;
# 3. arguments may alias: parallel regions are compiled with their arrays marked ``noalias`` (Numba's
#    parfor lowering does it), and :func:`noalias` marks a serial kernel's arguments the same way; a view
#    made inside the kernel that loops over it can lose that mark, so callers pass the flat views;
# 4. math.sqrt is a libm call, kept as a call where LLVM cannot prove its argument non-negative:
#    kernels/fmath.fsqrt is the intrinsic.
# The flat index arithmetic (3 c + k in uint64) makes LLVM check at run time that no index wraps around:
# one check per array, more than LLVM's default budget of 16, hence the raised threshold (set once per
# process, before any kernel compiles; it changes which loops may be vectorised, never what they compute).
_VECTORISE_OPTION = "-vectorize-scev-check-threshold=1024"


def _set_llvm_options() -> None:
    import llvmlite.binding as llvm

    # the option exists in every LLVM that Numba >= 0.59 ships (14 and later); an unknown option would end
    # the process, so an older or unexpected LLVM is left alone (the kernels then run scalar, as before)
    if llvm.llvm_version_info[0] >= 14:
        llvm.set_option("gingercal", _VECTORISE_OPTION)


_set_llvm_options()


def noalias(dispatcher):
    """Compile ``dispatcher`` (a serial ``njit`` kernel) with its array arguments marked ``noalias``.

    The promise (C's ``restrict``): no two array arguments of one call share memory.  Every caller of
    such a kernel passes distinct arrays.  It lets LLVM vectorise loops that load from one array and
    store to another without run-time overlap checks (which it cannot build for gathered loads).
    Numba has no public option for it; this sets the flag its own parfor lowering sets, through the
    dispatcher's compiler, and leaves the kernel as it was (scalar, still correct) where that hook is
    missing.  The cache does not key on the flag: each kernel so marked is always compiled with it.
    """
    compiler = getattr(dispatcher, "_compiler", None)
    base = getattr(compiler, "_customize_flags", None)
    if base is None:
        return dispatcher

    def customize(flags):
        flags = base(flags)
        flags.noalias = True
        return flags

    compiler._customize_flags = customize
    return dispatcher


def clone(dispatcher, suffix: str, replace: dict | None = None, flags: dict | None = None):
    """``dispatcher``'s function compiled again under its qualified name plus ``suffix`` (Numba's cache key), with
    some of its globals replaced (``replace``: name -> object, a compile-time constant or another kernel) and
    ``flags`` (:data:`NJIT` by default): a variant of a kernel without a second copy of its source."""
    import types

    from numba import njit

    f = dispatcher.py_func
    g = dict(f.__globals__)
    g.update(replace or {})
    new = types.FunctionType(f.__code__, g, f.__name__ + suffix, f.__defaults__, f.__closure__)
    new.__qualname__ = f.__qualname__ + suffix
    new.__module__ = f.__module__
    new.__doc__ = f.__doc__
    return njit(**(NJIT if flags is None else flags))(new)
