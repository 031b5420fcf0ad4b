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


@njit(**NJIT)
def _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, k, phi):
    # Rotate the body by phi about its own axis k: q <- q ⊗ (cos phi/2, sin phi/2 e_k),
    # and the body-frame momentum by the inverse rotation, L <- R_k(phi)^T L.
    # (Scalars in, tuple out: array arguments to inner functions cost a reference count each.)
    c = math.cos(0.5 * phi)
    s = math.sin(0.5 * phi)
    cp = math.cos(phi)
    sp = math.sin(phi)
    if k == 0:
        return (q0 * c - q1 * s, q1 * c + q0 * s, q2 * c + q3 * s, q3 * c - q2 * s,
                L0, cp * L1 + sp * L2, -sp * L1 + cp * L2)
    if k == 1:
        return (q0 * c - q2 * s, q1 * c - q3 * s, q2 * c + q0 * s, q3 * c + q1 * s,
                -sp * L2 + cp * L0, L1, cp * L2 + sp * L0)
    return (q0 * c - q3 * s, q1 * c + q2 * s, q2 * c - q1 * s, q3 * c + q0 * s,
            cp * L0 + sp * L1, -sp * L0 + cp * L1, L2)


@njit(**NJIT)
def _isotropic_rotation(q0, q1, q2, q3, w0, w1, w2, h):
    # q <- q ⊗ (cos(|ω|h/2), sin(|ω|h/2) ω̂) with ω in the body frame
    w = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if w == 0.0:
        return q0, q1, q2, q3
    c = math.cos(0.5 * h * w)
    s = math.sin(0.5 * h * w) / w
    b1 = s * w0
    b2 = s * w1
    b3 = s * w2
    return (q0 * c - q1 * b1 - q2 * b2 - q3 * b3,
            q0 * b1 + q1 * c + q2 * b3 - q3 * b2,
            q0 * b2 + q2 * c + q3 * b1 - q1 * b3,
            q0 * b3 + q3 * c + q1 * b2 - q2 * b1)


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
        q0, q1, q2, q3 = _isotropic_rotation(q0, q1, q2, q3, L0 / I0, L1 / I0, L2 / I0, h)
    else:
        q0, q1, q2, q3, L0, L1, L2 = _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, 2, 0.5 * h * L2 / I2)
        q0, q1, q2, q3, L0, L1, L2 = _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, 1, 0.5 * h * L1 / I1)
        q0, q1, q2, q3, L0, L1, L2 = _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, 0, h * L0 / I0)
        q0, q1, q2, q3, L0, L1, L2 = _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, 1, 0.5 * h * L1 / I1)
        q0, q1, q2, q3, L0, L1, L2 = _body_axis_rotation(q0, q1, q2, q3, L0, L1, L2, 2, 0.5 * h * L2 / I2)
    nrm = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return q0 / nrm, q1 / nrm, q2 / nrm, q3 / nrm, L0, L1, L2
