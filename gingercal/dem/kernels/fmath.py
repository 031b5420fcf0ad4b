"""Floating-point primitives for the kernels that LLVM's loop vectoriser must be able to widen."""

from __future__ import annotations

import llvmlite.ir as ir
import numpy as np
from numba import njit
from numba.core import types
from numba.extending import intrinsic

from gingercal.numba_config import NJIT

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


@intrinsic
def _bits(typingctx, x):
    # the bits of a float64 as an int64 (LLVM's bitcast)
    if not isinstance(x, types.Float) or x.bitwidth != 64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _from_bits(typingctx, i):
    # the float64 of an int64's bits
    if not isinstance(i, types.Integer) or i.bitwidth != 64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


_MAGNITUDE = np.int64(0x7FFFFFFFFFFFFFFF)


@njit(**NJIT, inline="always")
def order_key(x):
    """An int64 in the order of the float64 ``x`` (not NaN; -0.0 below +0.0): the loop vectoriser widens integer
    minima and maxima, not floating-point ones (their NaN rules), so the kernels reduce these keys instead."""
    b = _bits(x)
    return b ^ ((b >> 63) & _MAGNITUDE)


@njit(**NJIT, inline="always")
def from_key(k):
    """The float64 of an :func:`order_key`."""
    return _from_bits(k ^ ((k >> 63) & _MAGNITUDE))
