"""Floating-point primitives for the kernels that LLVM's loop vectoriser must be able to widen."""

from __future__ import annotations

import numpy as np
from numba.core import types
from numba.extending import intrinsic

# Unsigned constants for the flat index arithmetic of the vectorised kernels (3 c + k in uint64): a literal
# int64 mixed with a uint64 index would make the index a float in Numba (numba_config, "vectorised kernels").
U1 = np.uint64(1)
U2 = np.uint64(2)
U3 = np.uint64(3)
U4 = np.uint64(4)
U5 = np.uint64(5)
U6 = np.uint64(6)
U7 = np.uint64(7)
U8 = np.uint64(8)
U9 = np.uint64(9)


@intrinsic
def fsqrt(typingctx, x):
    """The IEEE square root of a float64 as LLVM's ``llvm.sqrt`` intrinsic (``sqrtsd``, ``vsqrtpd``).

    The same correctly rounded value as ``math.sqrt`` (NaN below zero), but Numba lowers ``math.sqrt``
    to a call of libm's ``sqrt``, which LLVM turns into the intrinsic only where it can prove the argument
    non-negative (errno): a loop holding such a call is not vectorised.  The contact law's square roots of
    products (R* δ, S_t m*, ...) are not provably non-negative to LLVM.
    """
    if not isinstance(x, types.Float) or x.bitwidth != 64:
        return None
    sig = types.float64(types.float64)

    def codegen(context, builder, signature, args):
        fn = builder.module.declare_intrinsic("llvm.sqrt", [args[0].type])
        return builder.call(fn, args)

    return sig, codegen
