"""Closest-point kernels of the wall elements, in the wall body's reference frame.

Element types and their 16-float geometry rows (``geom``):

* 0 infinite plane: point p (0:3), unit normal n (3:6) pointing into the particle side.
* 1 bounded plane (rectangle): p (0:3) centre, n (3:6), unit edge directions e1 (6:9), e2 (9:12),
  half-extents a (12), b (13).  One-sided: only spheres whose centre is on the +n side.
* 2 inside of a finite cylinder: axis point p (0:3) at mid-height, unit axis u (3:6),
  radius (6), half-length (7).  Spheres inside the mantle touch it; beyond the open ends any
  sphere can touch the rim circles (a lifted cylinder drags its bottom rim through the pile).
* 3 triangle: vertices a (0:3), b (3:6), c (6:9).  Two-sided.
* 4 fixed sphere: centre c (0:3), radius R_w (3).  gap = |x - c| - R_w, normal from the wall
  sphere's centre toward the particle sphere's centre, feature 0 (a bed of glued pieces is a
  set of these; the contact law uses the two-sphere reduced radius, see kernels/forces.py).

Every function returns ``(hit, gap, nx, ny, nz, feature)`` for a sphere centre x and radius r:
``gap`` is the distance from the centre to the surface (overlap = r - gap), ``n`` the unit normal
from the surface toward the sphere centre, ``feature`` 0 face, 1 edge / rim, 2 vertex.  ``hit``
is True when gap < r + margin.
"""

from __future__ import annotations

from numba import njit

from gingercal.dem.kernels.fmath import fsqrt
from gingercal.numba_config import NJIT

PLANE, RECTANGLE, CYLINDER, TRIANGLE, SPHERE = 0, 1, 2, 3, 4


@njit(**NJIT, inline="always")
def _plane(g, x0, x1, x2, r, margin):
    d = (x0 - g[0]) * g[3] + (x1 - g[1]) * g[4] + (x2 - g[2]) * g[5]
    # one-sided: a sphere entirely behind the plane is not in contact
    hit = (d < r + margin) and (d > -r)
    return hit, d, g[3], g[4], g[5], 0


@njit(**NJIT, inline="always")
def _rectangle(g, x0, x1, x2, r, margin):
    dx0 = x0 - g[0]
    dx1 = x1 - g[1]
    dx2 = x2 - g[2]
    dn = dx0 * g[3] + dx1 * g[4] + dx2 * g[5]
    if dn <= 0.0:
        return False, 0.0, g[3], g[4], g[5], 0
    s1 = dx0 * g[6] + dx1 * g[7] + dx2 * g[8]
    s2 = dx0 * g[9] + dx1 * g[10] + dx2 * g[11]
    c1 = min(max(s1, -g[12]), g[12])
    c2 = min(max(s2, -g[13]), g[13])
    feature = 0
    if c1 != s1 or c2 != s2:
        feature = 1 if (c1 == s1 or c2 == s2) else 2
    if feature == 0:
        return dn < r + margin, dn, g[3], g[4], g[5], 0
    q0 = g[0] + c1 * g[6] + c2 * g[9]
    q1 = g[1] + c1 * g[7] + c2 * g[10]
    q2 = g[2] + c1 * g[8] + c2 * g[11]
    v0 = x0 - q0
    v1 = x1 - q1
    v2 = x2 - q2
    d = fsqrt(v0 * v0 + v1 * v1 + v2 * v2)
    return d < r + margin, d, v0 / d, v1 / d, v2 / d, feature


@njit(**NJIT, inline="always")
def _cylinder(g, x0, x1, x2, r, margin):
    dx0 = x0 - g[0]
    dx1 = x1 - g[1]
    dx2 = x2 - g[2]
    s = dx0 * g[3] + dx1 * g[4] + dx2 * g[5]
    r0 = dx0 - s * g[3]
    r1 = dx1 - s * g[4]
    r2 = dx2 - s * g[5]
    rho = fsqrt(r0 * r0 + r1 * r1 + r2 * r2)
    R = g[6]
    h = g[7]
    if rho <= 1e-300:
        # on the axis: no wall is near (R >> r)
        return False, 0.0, 0.0, 0.0, 1.0, 0
    if abs(s) <= h:
        if rho >= R:
            # outside the mantle: not a contact of the inside wall
            return False, 0.0, 0.0, 0.0, 1.0, 0
        gap = R - rho
        return gap < r + margin, gap, -r0 / rho, -r1 / rho, -r2 / rho, 0
    # beyond an open end: the nearest point of the rim circle
    se = h if s > 0 else -h
    q0 = g[0] + se * g[3] + R * r0 / rho
    q1 = g[1] + se * g[4] + R * r1 / rho
    q2 = g[2] + se * g[5] + R * r2 / rho
    v0 = x0 - q0
    v1 = x1 - q1
    v2 = x2 - q2
    d = fsqrt(v0 * v0 + v1 * v1 + v2 * v2)
    return d < r + margin, d, v0 / d, v1 / d, v2 / d, 1


@njit(**NJIT, inline="always")
def _along_axis(g, w, x0, x1, x2):
    # x's offset from element w's point, its axis u (a plane's normal, a cylinder's axis) and the offset along u: a
    # plane's signed distance, a cylinder's axial coordinate
    dx0 = x0 - g[w, 0]
    dx1 = x1 - g[w, 1]
    dx2 = x2 - g[w, 2]
    u0 = g[w, 3]
    u1 = g[w, 4]
    u2 = g[w, 5]
    return dx0, dx1, dx2, u0, u1, u2, dx0 * u0 + dx1 * u1 + dx2 * u2


@njit(**NJIT, inline="always")
def plane_or_cylinder(kind, g, w, x0, x1, x2, r):
    """:func:`closest` (margin 0) for element ``w`` of ``g`` (the (nw, 16) geometry rows) when it is a PLANE or a
    CYLINDER, without branches (for the loop vectoriser): both are computed, as :func:`_plane` and :func:`_cylinder`
    compute them, and the element's type picks one.  The feature is not returned (0 or 1 at a rim)."""
    dx0, dx1, dx2, u0, u1, u2, d = _along_axis(g, w, x0, x1, x2)
    # cylinder: the axial coordinate s = d and the radial vector
    r0 = dx0 - d * u0
    r1 = dx1 - d * u1
    r2 = dx2 - d * u2
    rho = fsqrt(r0 * r0 + r1 * r1 + r2 * r2)
    R = g[w, 6]
    h = g[w, 7]
    mantle = abs(d) <= h
    se = h if d > 0 else -h
    v0 = x0 - (g[w, 0] + se * u0 + R * r0 / rho)
    v1 = x1 - (g[w, 1] + se * u1 + R * r1 / rho)
    v2 = x2 - (g[w, 2] + se * u2 + R * r2 / rho)
    dr = fsqrt(v0 * v0 + v1 * v1 + v2 * v2)
    gap = R - rho
    if kind == PLANE:
        return (d < r + 0.0) and (d > -r), d, u0, u1, u2
    if mantle:
        return rho > 1e-300 and rho < R and gap < r + 0.0, gap, -r0 / rho, -r1 / rho, -r2 / rho
    return rho > 1e-300 and dr < r + 0.0, dr, v0 / dr, v1 / dr, v2 / dr


@njit(**NJIT, inline="always")
def plane_only(kind, g, w, x0, x1, x2, r):
    """:func:`plane_or_cylinder` for an element that is a PLANE (``kind`` unread): its plane branch alone, the same
    operations (the wall kernel's chunks whose slots are all planes skip the cylinder's square roots and divisions)."""
    _dx0, _dx1, _dx2, u0, u1, u2, d = _along_axis(g, w, x0, x1, x2)
    return (d < r + 0.0) and (d > -r), d, u0, u1, u2


@njit(**NJIT, inline="always")
def _edge_dots(abx, aby, abz, acx, acy, acz, px, py, pz, vx, vy, vz):
    # (ab · (p - v), ac · (p - v)): where p lies against vertex v along the two edges from a
    wx, wy, wz = px - vx, py - vy, pz - vz
    return abx * wx + aby * wy + abz * wz, acx * wx + acy * wy + acz * wz


@njit(**NJIT, inline="always")
def triangle_closest(ax, ay, az, bx, by, bz, cx, cy, cz, px, py, pz):
    """The point of triangle (a, b, c) closest to p: barycentric (u, v), q = a + u (b - a) + v (c - a), and its
    feature (0 face, 1 edge, 2 vertex). Ericson, Real-Time Collision Detection (2005), section 5.1.5."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    d1, d2 = _edge_dots(abx, aby, abz, acx, acy, acz, px, py, pz, ax, ay, az)
    if d1 <= 0.0 and d2 <= 0.0:
        return 0.0, 0.0, 2
    d3, d4 = _edge_dots(abx, aby, abz, acx, acy, acz, px, py, pz, bx, by, bz)
    if d3 >= 0.0 and d4 <= d3:
        return 1.0, 0.0, 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        return d1 / (d1 - d3), 0.0, 1
    d5, d6 = _edge_dots(abx, aby, abz, acx, acy, acz, px, py, pz, cx, cy, cz)
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 1.0, 2
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        return 0.0, d2 / (d2 - d6), 1
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return 1.0 - w, w, 1
    den = 1.0 / (va + vb + vc)
    return vb * den, vc * den, 0


@njit(**NJIT, inline="always")
def _triangle(g, x0, x1, x2, r, margin):
    ax, ay, az = g[0], g[1], g[2]
    abx, aby, abz = g[3] - ax, g[4] - ay, g[5] - az
    acx, acy, acz = g[6] - ax, g[7] - ay, g[8] - az
    u, v, feature = triangle_closest(ax, ay, az, g[3], g[4], g[5], g[6], g[7], g[8], x0, x1, x2)
    qx = ax + u * abx + v * acx
    qy = ay + u * aby + v * acy
    qz = az + u * abz + v * acz
    v0 = x0 - qx
    v1 = x1 - qy
    v2 = x2 - qz
    d = fsqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if d < 1e-300:
        # centre on the triangle: use its face normal
        nx = aby * acz - abz * acy
        ny = abz * acx - abx * acz
        nz = abx * acy - aby * acx
        nn = fsqrt(nx * nx + ny * ny + nz * nz)
        return True, 0.0, nx / nn, ny / nn, nz / nn, feature
    return d < r + margin, d, v0 / d, v1 / d, v2 / d, feature


@njit(**NJIT, inline="always")
def _sphere(g, x0, x1, x2, r, margin):
    v0 = x0 - g[0]
    v1 = x1 - g[1]
    v2 = x2 - g[2]
    d = fsqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if d < 1e-300:
        # concentric spheres: no normal (cannot happen for a sphere that came from outside)
        return False, 0.0, 0.0, 0.0, 1.0, 0
    gap = d - g[3]
    return gap < r + margin, gap, v0 / d, v1 / d, v2 / d, 0


@njit(**NJIT, inline="always")
def closest(kind, g, x0, x1, x2, r, margin):
    """Dispatch on the element type; see the module docstring for the returned tuple."""
    if kind == PLANE:
        return _plane(g, x0, x1, x2, r, margin)
    if kind == RECTANGLE:
        return _rectangle(g, x0, x1, x2, r, margin)
    if kind == CYLINDER:
        return _cylinder(g, x0, x1, x2, r, margin)
    if kind == SPHERE:
        return _sphere(g, x0, x1, x2, r, margin)
    return _triangle(g, x0, x1, x2, r, margin)


@njit(**NJIT, inline="always")
def to_reference(b, x0, x1, x2, body_rot, body_pivot0, body_pivot):
    """A world point in wall body b's reference frame, where its elements' geometry is given:
    R_bᵀ (x − pivot_b) + pivot0_b."""
    d0 = x0 - body_pivot[b, 0]
    d1 = x1 - body_pivot[b, 1]
    d2 = x2 - body_pivot[b, 2]
    return (body_rot[b, 0, 0] * d0 + body_rot[b, 1, 0] * d1 + body_rot[b, 2, 0] * d2 + body_pivot0[b, 0],
            body_rot[b, 0, 1] * d0 + body_rot[b, 1, 1] * d1 + body_rot[b, 2, 1] * d2 + body_pivot0[b, 1],
            body_rot[b, 0, 2] * d0 + body_rot[b, 1, 2] * d1 + body_rot[b, 2, 2] * d2 + body_pivot0[b, 2])


@njit(**NJIT, inline="always")
def to_world(b, m0, m1, m2, body_rot):
    """A direction given in wall body b's reference frame, in the world: R_b m."""
    return (body_rot[b, 0, 0] * m0 + body_rot[b, 0, 1] * m1 + body_rot[b, 0, 2] * m2,
            body_rot[b, 1, 0] * m0 + body_rot[b, 1, 1] * m1 + body_rot[b, 1, 2] * m2,
            body_rot[b, 2, 0] * m0 + body_rot[b, 2, 1] * m1 + body_rot[b, 2, 2] * m2)
