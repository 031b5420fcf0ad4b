"""Quaternion kernels: rotation of vectors, and the NO_SQUISH free-rotation flow of an asymmetric rigid body.

The free rotation of a rigid body with principal moments ``I`` and body-frame angular
momentum ``L`` is split into the three exactly solvable flows of ``T_k = L_k² / (2 I_k)``
(a rotation about body axis k by ``h L_k / I_k``) and composed symmetrically
(3, 2, 1, 2, 3), as in Miller, Eleftheriou, Pattnaik, Ndirango, Newns & Martyna,
J. Chem. Phys. 116 (2002) 8649 ("NO_SQUISH").  Each sub-flow rotates the body and its
body-frame momentum together, so the world angular momentum is conserved to round-off
and the energy error stays bounded (second order, symplectic).
"""

from __future__ import annotations

import math

from numba import njit

from gingercal.numba_config import NJIT


@njit(**NJIT)
def quat_rotate(q0, q1, q2, q3, vx, vy, vz):
    """Rotate the vector v by the unit quaternion q = (q0, q1, q2, q3): R(q) v (body -> world)."""
    # t = 2 q_vec × v ; v' = v + q0 t + q_vec × t
    tx = 2.0 * (q2 * vz - q3 * vy)
    ty = 2.0 * (q3 * vx - q1 * vz)
    tz = 2.0 * (q1 * vy - q2 * vx)
    return (vx + q0 * tx + (q2 * tz - q3 * ty),
            vy + q0 * ty + (q3 * tx - q1 * tz),
            vz + q0 * tz + (q1 * ty - q2 * tx))


@njit(**NJIT)
def quat_rotate_inv(q0, q1, q2, q3, vx, vy, vz):
    """R(q)^T v (world -> body)."""
    return quat_rotate(q0, -q1, -q2, -q3, vx, vy, vz)


#: Below this |angle| (rad) :func:`cos_sinc` uses the Taylor series of cos x and sin(x)/x to x^6: the first
#: terms left out are below 3e-21 relative, so the values are those of math.cos and math.sin to round-off.
SMALL_ANGLE = 1e-2


@njit(**NJIT)
def series_cos_sinc(x):
    """(cos x, sin(x) / x) by their Taylor series to x^6: exact to round-off for |x| < SMALL_ANGLE only."""
    x2 = x * x
    return (1.0 - x2 * (0.5 - x2 * (1.0 / 24.0 - x2 * (1.0 / 720.0))),
            1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0))))


@njit(**NJIT)
def cos_sinc(x):
    """(cos x, sin(x) / x); by their Taylor series below |x| = SMALL_ANGLE (a step's rotation angles are ~1e-3)."""
    if abs(x) < SMALL_ANGLE:
        return series_cos_sinc(x)
    return math.cos(x), math.sin(x) / x


@njit(**NJIT)
def cos_sin(x):
    """(cos x, sin x), the series of :func:`cos_sinc` below |x| = SMALL_ANGLE."""
    c, sc = cos_sinc(x)
    return c, x * sc


@njit(**NJIT)
def _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, k, phi):
    # Rotate the body by phi about its own axis k: q <- q ⊗ (cos phi/2, sin phi/2 e_k),
    # and the body-frame momentum by the inverse rotation, L <- R_k(phi)^T L.
    # (Scalars in, tuple out: array arguments to inner functions cost a reference count each.)
    c, s = cos_sin(0.5 * phi)
    cp, sp = cos_sin(phi)
    if k == 0:
        return (q0 * c - q1 * s, q1 * c + q0 * s, q2 * c + q3 * s, q3 * c - q2 * s,
                L0, cp * L1 + sp * L2, -sp * L1 + cp * L2)
    if k == 1:
        return (q0 * c - q2 * s, q1 * c - q3 * s, q2 * c + q0 * s, q3 * c + q1 * s,
                -sp * L2 + cp * L0, L1, cp * L2 + sp * L0)
    return (q0 * c - q3 * s, q1 * c + q2 * s, q2 * c - q1 * s, q3 * c + q0 * s,
            cp * L0 + sp * L1, -sp * L0 + cp * L1, L2)


@njit(**NJIT)
def isotropic_turn(q0, q1, q2, q3, w0, w1, w2, h, c, sc):
    """q ⊗ (cos x, sin x ω̂), x = |ω| h / 2, ω in the body frame, from c = cos x and sc = sin(x) / x."""
    # sin(x) / |ω| = (h / 2) sin(x) / x: no division
    s = 0.5 * h * sc
    b1 = s * w0
    b2 = s * w1
    b3 = s * w2
    return (q0 * c - q1 * b1 - q2 * b2 - q3 * b3,
            q0 * b1 + q1 * c + q2 * b3 - q3 * b2,
            q0 * b2 + q2 * c + q3 * b1 - q1 * b3,
            q0 * b3 + q3 * c + q1 * b2 - q2 * b1)


@njit(**NJIT)
def _isotropic_rotation(q0, q1, q2, q3, w0, w1, w2, h):
    # q <- q ⊗ (cos(|ω|h/2), sin(|ω|h/2) ω̂) with ω in the body frame
    w = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if w == 0.0:
        return q0, q1, q2, q3
    # the half angle x = |ω| h / 2 of a step is small (1.4e-3 at most in a settling S2 pile): the series
    c, sc = cos_sinc(0.5 * h * w)
    return isotropic_turn(q0, q1, q2, q3, w0, w1, w2, h, c, sc)


@njit(**NJIT)
def renormalised(q0, q1, q2, q3):
    """q / |q|, or q itself when |q| is within 5e-15 of 1 (the flows are exact rotations: round-off only)."""
    n2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    if abs(n2 - 1.0) <= 1e-14:
        # |q| within 5e-15 of 1: leave it (the square root and division were a fifth of a sphere's step)
        return q0, q1, q2, q3
    inv = 1.0 / math.sqrt(n2)  # one division, not four
    return q0 * inv, q1 * inv, q2 * inv, q3 * inv


@njit(**NJIT)
def free_rotation(q0, q1, q2, q3, L0, L1, L2, I0, I1, I2, h):
    """The free-body flow of (q, L_body) over time ``h`` (NO_SQUISH 3-2-1-2-3 splitting).

    Parameters
    ----------
    q0, q1, q2, q3 : float
        Unit quaternion (w, x, y, z), body -> world.
    L0, L1, L2 : float, kg m²/s
        Body-frame angular momentum.
    I0, I1, I2 : float, kg m²
        Principal moments.
    h : float, s

    Returns
    -------
    (q0, q1, q2, q3, L0, L1, L2) after the flow; q renormalised (the flows are exact rotations,
    this only removes round-off drift).
    """
    if I0 == I1 and I1 == I2:
        # isotropic body (a sphere): the free flow is one exact rotation about the constant ω
        iI = 1.0 / I0
        q0, q1, q2, q3 = _isotropic_rotation(q0, q1, q2, q3, L0 * iI, L1 * iI, L2 * iI, h)
    else:
        q0, q1, q2, q3, L0, L1, L2 = _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, 2, 0.5 * h * L2 / I2)
        q0, q1, q2, q3, L0, L1, L2 = _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, 1, 0.5 * h * L1 / I1)
        q0, q1, q2, q3, L0, L1, L2 = _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, 0, h * L0 / I0)
        q0, q1, q2, q3, L0, L1, L2 = _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, 1, 0.5 * h * L1 / I1)
        q0, q1, q2, q3, L0, L1, L2 = _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, 2, 0.5 * h * L2 / I2)
    q0, q1, q2, q3 = renormalised(q0, q1, q2, q3)
    return q0, q1, q2, q3, L0, L1, L2
