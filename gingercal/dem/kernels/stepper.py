"""The compiled stepping loop: N steps of the whole engine in one call, with Verlet-list rebuilds inside.

Status codes written to ``info[1]``: 0 done, 1 a rebuild needs more pair / wall-contact / clump-pair capacity
(``info[3]``, ``info[4]``, ``info[7]`` give the sizes; nothing was modified, the caller grows the arrays and
resumes the same step with ``info[5] = 1``), 2 a NaN appeared, 3 a clump exceeded ``max_speed``.
``info[0]`` counts the steps completed, ``info[2]`` the rebuilds, ``info[8]`` the near lists made
(neighbours.near_fill), ``info[9]`` the steps whose kick, drift and placement the step before did (run_steps),
``info[10]`` the local rule's measures (integrate.local_pair_spans) and ``info[11]`` the steps at which the global
pair bound asked for a rebuild and the local rule found none due.
"""

from __future__ import annotations

import math

from numba import njit

from gingercal.dem.kernels.contact_law import EPSD
from gingercal.dem.kernels.forces import (
    pair_forces,
    pair_forces_spheres,
    planes_and_cylinders,
    single_material,
    sphere_forces_kick,
    sphere_forces_kick_spheres,
    uniform_spheres,
)
from gingercal.dem.kernels.integrate import (
    LOCAL_BITS,
    NEAR_LEFT,
    PAIR_LOCAL,
    all_plain_spheres,
    kick_drift_left,
    kick_drift_place,
    kick_drift_place_spheres,
    local_far,
    local_pair_spans,
    max_speeds,
    move_wall_bodies,
    needs_rebuild,
    needs_rebuild_keys,
    needs_rebuild_near,
    place_spheres,
    wall_displacement,
)
from gingercal.dem.kernels.neighbours import (
    arena_size,
    arenas_fit,
    bin_spheres,
    carry_history,
    clump_clearance,
    clump_pair_scan,
    compact_arenas,
    grid_setup,
    near_count,
    near_fill,
    near_scatter,
    near_spread,
    pair_scan,
    pair_scan_arena,
    pair_scan_once,
    prefix,
    row_owners,
    transpose,
    wall_reach,
    wall_scan,
    wall_scan_arena,
    wall_scan_once,
    wall_sphere_grid,
)
from gingercal.numba_config import NJIT, NJIT_PARALLEL, clone, noalias

OK, GROW, NAN, RUNAWAY = 0, 1, 2, 3

#: The near list (neighbours.near_fill): the pair kernel of the spheres' path computes the listed pairs closer than a
#: margin, a list made again whenever the spheres may have moved it.  Its first margin, as a fraction of the skin;
#: then, at each list the motion asks for, the margin times sqrt(NEAR_STEPS / the steps the last list lasted), kept
#: between NEAR_MIN and NEAR_MAX of the skin: wide while the spheres flow (fewer lists), narrow at rest (fewer pairs)
NEAR_FRACTION = 0.25
NEAR_STEPS = 16.0
NEAR_MIN = 0.0625
NEAR_MAX = 0.5

# True in the serial clone of rebuild (a compile-time constant to Numba): one scan pass instead of two
_ONE_PASS = False

#: The local rule's bound on the squared span of two neighbouring cubes' boxes (integrate.local_pair_spans), in its
#: units: the skin less four units (the boxes are rounded outward already)
_LOCAL_LIM2 = (float(1 << LOCAL_BITS) - 4.0) ** 2


@njit(**NJIT, inline="always")
def _copy_rows(n, j, h, hr, out_j, out_h, out_hr, rolling_hist):
    # the first n slots of a contact list (partner index, history, rolling history) into another's
    for p in range(n):
        out_j[p] = j[p]
        for k in range(h.shape[1]):
            out_h[p, k] = h[p, k]
        if rolling_hist:
            for k in range(3):
                out_hr[p, k] = hr[p, k]


@njit(**NJIT)
def _keep_lists(m, row_start, pair_j, ht, hr, old_start, old_j, old_ht, old_hr, wall_start, wall_k, wht, whr,
                old_wstart, old_wk, old_wht, old_whr, rolling_hist):
    # copy the current pair and wall-contact lists with their histories (the history lookup of a rebuild)
    for s in range(m + 1):
        old_start[s] = row_start[s]
        old_wstart[s] = wall_start[s]
    _copy_rows(row_start[m], pair_j, ht, hr, old_j, old_ht, old_hr, rolling_hist)
    _copy_rows(wall_start[m], wall_k, wht, whr, old_wk, old_wht, old_whr, rolling_hist)


@njit(**NJIT)
def rebuild(sx, sr, sclump, rmax, skin, grid, cell_of, cell_start, cell_list, cell_xyz, counts, row_start, pair_j, ht, hr,
            old_start, old_j, old_ht, old_hr, tcount, tstart, tlist, wall_type, wall_body, wall_geom, body_rot,
            body_pivot0, body_pivot, build_rot, build_pivot, reach, wcounts, wall_start, wall_k, wht, whr,
            old_wstart, old_wk, old_wht, old_whr, wscratch, sx_build, wplain, wsph, wsph_x, wgrid, wcell_of,
            wcell_start, wcell_list, wcell_xyz, cpos, clump_start, cbr, cid, cgrid, ccell_of, ccell_start, ccell_list,
            ccell_xyz, cc_start, cc_list, sclear, cclear, rolling_hist, info):
    """Rebuild the pair list and the wall candidates, carrying histories over; 0, or GROW if too small.

    The parallel build scans once into scratch arenas sized by the current lists (``tlist`` for the
    pairs, ``wscratch`` for the wall candidates) and moves the rows into place, or (when an arena is
    too small) counts every row first, then fills; the serial
    build (``_ONE_PASS``) scans once with running offsets after keeping a copy of the current lists,
    and puts that copy back when the new lists do not fit: either way GROW leaves the lists and
    histories as they were.

    With the clumps' broad phase (``cbr``, their bounding radii, not empty) the clumps are binned instead
    of the spheres and :func:`clump_pair_scan` lists the clump pairs whose bounding spheres are closer
    than the skin; the sphere rows are then scanned through them (``neighbours._pair_row_clumps``): the
    same lists.  GROW with ``info[7]`` > 0 asks for more clump-pair slots (``cc_list``).
    """
    m = sx.shape[0]
    info[7] = 0
    if cbr.shape[0] > 0:
        cmax = 0.0
        for c in range(cbr.shape[0]):
            cmax = max(cmax, cbr[c])
        grid_setup(cpos, cmax, skin, ccell_start.shape[0] - 1, cgrid)
        bin_spheres(cpos, cgrid, ccell_of, ccell_start, ccell_list, ccell_xyz)
        ncc = clump_pair_scan(cpos, cbr, cid, skin, cgrid, ccell_start, ccell_list, ccell_xyz, cc_start, cc_list)
        if ncc > cc_list.shape[0]:
            info[3] = 0
            info[4] = 0
            info[7] = ncc
            return GROW
    else:
        grid_setup(sx, rmax, skin, cell_start.shape[0] - 1, grid)
        bin_spheres(sx, grid, cell_of, cell_start, cell_list, cell_xyz)
    wall_sphere_grid(rmax, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, wsph, wsph_x,
                     wgrid, wcell_of, wcell_start, wcell_list, wcell_xyz)
    if _ONE_PASS:
        _keep_lists(m, row_start, pair_j, ht, hr, old_start, old_j, old_ht, old_hr, wall_start, wall_k, wht, whr,
                    old_wstart, old_wk, old_wht, old_whr, rolling_hist)
        npairs = pair_scan_once(sx, sr, sclump, skin, grid, cell_start, cell_list, cell_xyz, cpos, cbr, clump_start,
                                cc_start, cc_list, row_start, pair_j)
        nwall = wall_scan_once(sx, sr, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot,
                               wall_start, wall_k, wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear)
        if npairs > pair_j.shape[0] or nwall > wall_k.shape[0]:
            for s in range(m + 1):
                row_start[s] = old_start[s]
                wall_start[s] = old_wstart[s]
            for p in range(row_start[m]):
                pair_j[p] = old_j[p]
            for p in range(wall_start[m]):
                wall_k[p] = old_wk[p]
            info[3] = npairs
            info[4] = nwall
            return GROW
    else:
        # one pass into scratch arenas (tlist, rebuilt below) when they hold the new rows, else count first
        arena = arena_size(row_start) <= tlist.shape[0]
        if arena:
            pair_scan_arena(sx, sr, sclump, skin, grid, cell_start, cell_list, cell_xyz, cpos, cbr, clump_start,
                            cc_start, cc_list, counts, row_start, tlist)
            arena = arenas_fit(row_start, counts)
        if not arena:
            pair_scan(sx, sr, sclump, skin, grid, cell_of, cell_start, cell_list, cell_xyz, cpos, cbr, clump_start,
                      cc_start, cc_list, counts, row_start, pair_j, False)
        warena = arena_size(wall_start) <= wscratch.shape[0]
        if warena:
            wall_scan_arena(sx, sr, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, wcounts,
                            wall_start, wscratch, wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear)
            warena = arenas_fit(wall_start, wcounts)
        if not warena:
            wall_scan(sx, sr, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, wcounts,
                      wall_start, wall_k, False, wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear)
        npairs = 0
        nwall = 0
        for s in range(m):
            npairs += counts[s]
            nwall += wcounts[s]
        if npairs > pair_j.shape[0] or nwall > wall_k.shape[0]:
            info[3] = npairs
            info[4] = nwall
            return GROW
        _keep_lists(m, row_start, pair_j, ht, hr, old_start, old_j, old_ht, old_hr, wall_start, wall_k, wht, whr,
                    old_wstart, old_wk, old_wht, old_whr, rolling_hist)
        prefix(counts, row_start)
        if arena:
            compact_arenas(old_start, tlist, row_start, pair_j)
        else:
            pair_scan(sx, sr, sclump, skin, grid, cell_of, cell_start, cell_list, cell_xyz, cpos, cbr, clump_start,
                      cc_start, cc_list, counts, row_start, pair_j, True)
        prefix(wcounts, wall_start)
        if warena:
            compact_arenas(old_wstart, wscratch, wall_start, wall_k)
        else:
            wall_scan(sx, sr, skin, wall_type, wall_body, wall_geom, body_rot, body_pivot0, body_pivot, wcounts,
                      wall_start, wall_k, True, wplain, wsph, wgrid, wcell_start, wcell_list, wcell_xyz, sclear)
    carry_history(row_start, pair_j, old_start, old_j, m, old_ht, old_hr, ht, hr, rolling_hist)
    transpose(m, row_start, pair_j, npairs, tcount, tstart, tlist)
    carry_history(wall_start, wall_k, old_wstart, old_wk, m, old_wht, old_whr, wht, whr, rolling_hist)
    clump_clearance(sclear, clump_start, cclear)
    for s in range(m):
        for k in range(3):
            sx_build[s, k] = sx[s, k]
    for b in range(body_rot.shape[0]):
        for k in range(3):
            build_pivot[b, k] = body_pivot[b, k]
            for kk in range(3):
                build_rot[b, k, kk] = body_rot[b, k, kk]
    wall_reach(sx, body_pivot, reach)
    for b in range(reach.shape[0]):
        reach[b] += rmax + skin
    info[2] += 1
    return OK


@njit(**NJIT)
def near_list(sx, sr, sx_build, row_start, pair_j, ht, margin, tcount, near_start, near_j, near_i, near_op, near_ht,
              tstart, tlist, near_disp):
    """Make the near list of the pair list (neighbours.near_fill: the pairs closer than ``margin``), its transposed
    index (``tstart``, ``tlist``, which holds the pairs' flags first) and the spheres' displacements since the last
    build as it is made (``near_disp``, integrate.needs_rebuild_near); returns its length."""
    m = sr.shape[0]
    near_count(sx, sr, row_start, pair_j, margin, tcount, tlist)
    n = prefix(tcount, near_start)
    near_fill(row_start, pair_j, ht, tlist, near_start, near_j, near_i, near_op, near_ht)
    transpose(m, near_start, near_j, n, tcount, tstart, tlist)
    for s in range(m):
        for k in range(3):
            near_disp[s, k] = sx[s, k] - sx_build[s, k]
    return n


@njit(**NJIT)
def whole_list(n, row_start, pair_j, pair_i, near_op, near_ht, ht, pair_f, pair_tj, tcount, tstart, tlist):
    """The pair list's arrays as the whole list's again, from the near list of length ``n``: histories, forces and
    torques (zero for the pairs left out, which do not touch), rows of the pairs and the transposed index."""
    m = row_start.shape[0] - 1
    npairs = row_start[m]
    near_scatter(n, near_op, near_ht, ht)
    near_spread(n, npairs, near_op, pair_f)
    near_spread(n, npairs, near_op, pair_tj)
    row_owners(row_start, pair_i)
    transpose(m, row_start, pair_j, npairs, tcount, tstart, tlist)


@njit(**NJIT, inline="always")
def _grid_reach(grid):
    # the largest |coordinate| of the dense grid's box (grid: neighbours.grid_setup)
    nx = max(1.0, grid[5])
    ny = max(1.0, grid[6])
    n = (nx, ny, max(1.0, grid[4] / (nx * ny)))
    r = 0.0
    for k in range(3):
        r = max(r, abs(grid[k]), abs(grid[k] + n[k] * grid[3]))
    return r


@njit(**NJIT, inline="always")
def _any_positive_column(table, c):
    for a in range(table.shape[0]):
        if table[a, c] > 0:
            return True
    return False


@njit(**NJIT, inline="always")
def _any_positive(table):
    for a in range(table.shape[0]):
        for b in range(table.shape[1]):
            if table[a, b] > 0.0:
                return True
    return False


@njit(**NJIT)
def run_steps(nsteps, dt, g0, g1, g2, skin, model, clip, epsd_damping, check_interval, max_speed, alpha, vref, kappa,
              cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, cw, cdisp, clump_start, cwn, csph,
              sclump, soffset, sr, smat, sx, sx_build, sf, st, esph,
              rmax, grid, cell_of, cell_start, cell_list, cell_xyz, counts, row_start, pair_j, pair_i, ht, hr, pair_f,
              pair_tj,
              old_start, old_j, old_ht, old_hr, tcount, tstart, tlist,
              wall_type, wall_body, wall_mat, wall_geom, body_rot, body_pivot0, body_pivot, body_vel, body_omega,
              build_rot, build_pivot, reach, wcounts, wall_start, wall_k, wht, whr, old_wstart, old_wk, old_wht,
              old_whr, wact, wscratch, wplain, wsph, wsph_x, wgrid, wcell_of, wcell_start, wcell_list, wcell_xyz,
              cbr, cid, cgrid, ccell_of, ccell_start, ccell_list, ccell_xyz, cc_start, cc_list, cbox, cclear, sclear,
              pbuf, ibuf, near_op, near_disp, near_state, near_keys, E_star, G_star, beta, mu_s, mu_r, cohesion,
              restitution, rolling_hist, info):
    """Advance the system by ``nsteps`` steps of ``dt`` (see the module docstring for ``info``).

    ``near_state``: the near list's margin (m; math.inf: every listed pair, as without it, and no adaptation) and
    the steps a list should last (NEAR_STEPS); the margin reached is written back at the end.
    ``near_keys`` (forces.WALL_BLOCKS, integrate.NEAR_KEYS) int64: the scratch of the fused completion and
    integrator (below).
    ``info[5] == 1`` on entry resumes a step whose rebuild needed growth: its drift is not repeated.
    ``info[6] == 1`` forces a rebuild at the first step (after set-up or a change of walls).
    ``nsteps == 0`` only evaluates the forces of the current state (no motion, no history change
    except the approach speed a contact records at its first overlap when ``alpha`` > 0).
    ``alpha``, ``vref`` (m/s): speed-dependent restitution (off at 0); ``kappa``: friction anisotropy
    (isotropic at 1); ``cohesion`` (Pa), ``restitution``: (nmat, nmat) tables (docs/contact-law.md).
    """
    resume = info[5] == 1
    force = info[6] == 1 or resume
    # none of the optional laws on: the force kernels' clones without them (forces._OPTIONAL)
    plain = not (alpha > 0.0) and kappa == 1.0 and not _any_positive(cohesion)
    # every clump a sphere at its centre of mass (S2, the beds of spheres): the vectorised integrator, and
    # with the plain laws and constant-torque rolling the vectorised pair kernel
    spheres = all_plain_spheres(csph, cinertia)
    sphere_pairs = spheres and plain and model != EPSD and ht.shape[1] == 3
    # and then, with walls of infinite planes and cylinders only, the vectorised wall contacts, gather and half kick
    sphere_walls = sphere_pairs and wht.shape[1] == 3 and planes_and_cylinders(wall_type)
    # its flat views (the arrays do not change within a call), and the spheres' one material if they share one
    mat1 = single_material(smat)
    # and, for the vectorised pair kernel, whether they share one radius and mass too (a clump's mass is per clump)
    uni = sphere_pairs and mat1 >= 0 and uniform_spheres(sr, cmass)
    sx_f = sx.reshape(-1)
    cvel_f = cvel.reshape(-1)
    cw_f = cw.reshape(-1)
    pair_f_f = pair_f.reshape(-1)
    pair_tj_f = pair_tj.reshape(-1)
    cpos_f = cpos.reshape(-1)
    wht_f = wht.reshape(-1)
    cquat_f = cquat.reshape(-1)
    cL_f = cL.reshape(-1)
    cforce_f = cforce.reshape(-1)
    ctorque_f = ctorque.reshape(-1)
    cinertia_f = cinertia.reshape(-1)
    sx_build_f = sx_build.reshape(-1)
    cbox_f = cbox.reshape(-1)
    near_disp_f = near_disp.reshape(-1)
    # With walls that do not move, the spheres' completion of a step goes on, block by block, to the next step's
    # half kick, drift and placement and its part of the next rebuild check while the block's data are in its thread's
    # cache (forces.sphere_forces_kick_spheres' ``drift``): one parallel region and one serial pass over the spheres a
    # step less, the same operations on the same values. Not at the last step of a call, nor at the steps that end
    # with the NaN and speed check (which must see the state of their own step). ``drifted``: this step's integrator
    # ran so.
    static_walls = True
    for b in range(body_vel.shape[0]):
        for c in range(3):
            if body_vel[b, c] != 0.0 or body_omega[b, c] != 0.0:
                static_walls = False
    drifted = False
    info[5] = 0
    prime = nsteps == 0
    if prime:
        # Forces of the initial state (velocity Verlet needs them before the first kick), evaluated
        # with dt = 0 so that histories and energy counters do not move.
        resume = True
        force = True
        nsteps = 1
        dt = 0.0
        place_spheres(cpos, cquat, cL, cinertia, cw, cwn, csph, clump_start, soffset, sx, sx_build, cdisp, cbox)
    # The spheres' pair kernel runs over the near list (neighbours.near_fill), made from the pair list at the first
    # step of a call (the lists may have been renumbered or restored since the last), after each rebuild and whenever
    # the spheres may have moved its margin; it lives in the slots of the rebuild's copy of the old lists (old_start,
    # old_j, old_ht, free between rebuilds), pair_i, pair_f, pair_tj and the transposed index. ``near``: its length,
    # -1 while there is none; every return puts the whole list's arrays back (whole_list), as without it.
    near = -1
    near_k = 0  # the step of the current near list
    margin = near_state[0]
    adapt = margin < math.inf and near_state[1] > 0.0
    old_ht_f = old_ht.reshape(-1)  # the near list's histories, flat
    # The local rebuild rule (integrate.local_pair_spans) for the spheres' path, when the rebuild bins the spheres
    # (not the clumps' broad phase): the build's cell coordinates are then in cell_xyz. ``far``: the gap of spheres of
    # cubes apart, against which the global pair bound still rebuilds (0: the rule off). ``lspan``: the span (m) the
    # last local measure found, -1 when there was none since the last rebuild; ``ld*``: since then, a bound of how far
    # each displacement component moved (the sum of dt max |v|): the span stays below lspan + 2 |ld|, and while that
    # is below the skin the measure is not taken again.
    far = local_far(rmax, skin) if sphere_pairs and cbr.shape[0] == 0 else 0.0
    lspan = -1.0
    ld0 = ld1 = ld2 = lround = 0.0
    for k in range(nsteps):
        if not (resume and k == 0):
            if drifted:
                pass  # the last step's completion stepped the spheres on
            elif spheres:
                kick_drift_place_spheres(cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, dt, cw, cwn, csph,
                                         clump_start, soffset, sx, sx_build, cdisp, cbox)
            else:
                kick_drift_place(cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, dt, cw, cwn, csph,
                                 clump_start, soffset, sx, sx_build, cdisp, cbox)
            move_wall_bodies(body_rot, body_pivot, body_vel, body_omega, dt)
        wdisp = wall_displacement(body_rot, body_pivot, build_rot, build_pivot, reach)
        if force:
            check = 2
        elif sphere_pairs:
            check = needs_rebuild_keys(near_keys, skin, margin, far) if drifted else -1
            if check < 0:
                check = needs_rebuild_near(cdisp, cbox, cclear, wdisp, skin, near_disp, margin, far)
            if lspan >= 0.0:
                # each sphere moved by dt v this step (v: the drift's velocities, still in cvel); the boxes of the
                # last local measure grew by at most that, component by component, and the round-off of the drift
                v0m, v1m, v2m = max_speeds(cvel_f)
                ld0 += dt * v0m + lround
                ld1 += dt * v1m + lround
                ld2 += dt * v2m + lround
            if check >= PAIR_LOCAL:
                # the global pair bound fired (below the far gap, no wall within reach): region by region
                check -= PAIR_LOCAL
                grown = lspan + 2.0 * (1.0 + 1e-9) * math.sqrt(ld0 * ld0 + ld1 * ld1 + ld2 * ld2)
                if not (lspan >= 0.0 and grown <= skin * (1.0 - 1e-9)):
                    w2 = local_pair_spans(sx, sx_build, cell_xyz, grid, skin, cell_start, counts, _LOCAL_LIM2)
                    info[10] += 1
                    if w2 >= 0.0 and w2 <= _LOCAL_LIM2:
                        lspan = math.sqrt(w2) * (skin / float(1 << LOCAL_BITS))
                        ld0 = ld1 = ld2 = 0.0
                        # the drift's round-off, a step: half an ulp of x + dt v, |x| below the grid's reach and far
                        lround = 4.5e-16 * (_grid_reach(grid) + far)
                    else:
                        check = 2
                if check != 2:
                    info[11] += 1
        else:
            check = 2 if needs_rebuild(cdisp, cbox, cclear, wdisp, skin) else 0
        if check == 2:
            if near >= 0:
                near_scatter(near, near_op, old_ht, ht)  # the rebuild carries the histories over, and uses old_*
            status = rebuild(sx, sr, sclump, rmax, skin, grid, cell_of, cell_start, cell_list, cell_xyz, counts, row_start,
                             pair_j, ht, hr, old_start, old_j, old_ht, old_hr, tcount, tstart, tlist, wall_type,
                             wall_body, wall_geom, body_rot, body_pivot0, body_pivot, build_rot, build_pivot, reach,
                             wcounts, wall_start, wall_k, wht, whr, old_wstart, old_wk, old_wht, old_whr, wscratch,
                             sx_build, wplain, wsph, wsph_x, wgrid, wcell_of, wcell_start, wcell_list, wcell_xyz,
                             cpos, clump_start, cbr, cid, cgrid, ccell_of, ccell_start, ccell_list, ccell_xyz,
                             cc_start, cc_list, sclear, cclear, rolling_hist, info)
            if status != OK:
                if near >= 0:  # the histories are back already; the lists are as they were
                    near_spread(near, row_start[sr.shape[0]], near_op, pair_f)
                    near_spread(near, row_start[sr.shape[0]], near_op, pair_tj)
                    row_owners(row_start, pair_i)
                info[1] = status
                info[5] = 0 if prime else 1
                return
            force = False
            info[6] = 0
            near = -1
            lspan = -1.0
            for c in range(cdisp.shape[0]):
                cdisp[c] = 0.0
        if sphere_pairs:
            if near < 0 or check == 1:
                if near >= 0:
                    near_scatter(near, near_op, old_ht, ht)
                    if adapt:
                        margin *= math.sqrt(near_state[1] / max(1, k - near_k))
                        margin = min(NEAR_MAX * skin, max(NEAR_MIN * skin, margin))
                near_k = k
                near = near_list(sx, sr, sx_build, row_start, pair_j, ht, margin, tcount, old_start, old_j, pair_i,
                                 near_op, old_ht, tstart, tlist, near_disp)
                info[8] += 1
            pair_forces_spheres(sx_f, sr, smat, cvel_f, cw_f, cwn, cmass, old_start, old_j, pair_i, old_ht_f, pair_f_f,
                                pair_tj_f, sf, st, esph, E_star, G_star, beta, mu_s, mu_r, mat1, uni, model, clip, dt,
                                pbuf)
        if plain:
            if not sphere_pairs:
                pair_forces_plain(sx, sr, smat, sclump, cpos, cquat, cvel, cw, cwn, csph, cmass, cinertia,
                                  row_start, pair_j, ht, hr, pair_f, pair_tj, sf, st, esph, E_star, G_star, beta,
                                  mu_s, mu_r, cohesion, restitution, model, clip, epsd_damping, dt, rolling_hist,
                                  alpha, vref, kappa)
            if sphere_walls:
                drifted = (static_walls and not prime and k + 1 < nsteps
                           and (info[0] + 1) % check_interval != 0)
                # the walls do not move: the next step's check sees the displacement they have now
                wnext = wall_displacement(body_rot, body_pivot, build_rot, build_pivot, reach) if drifted else 0.0
                sphere_forces_kick_spheres(sx_f, sr, smat, cpos_f, cquat_f, cvel_f, cw_f, cwn, cmass, tstart, tlist,
                                           pair_f, pair_tj, wall_start, wall_k, wht_f, wact, wall_type, wall_body,
                                           wall_mat, wall_geom, body_rot, body_pivot0, body_pivot, body_vel, body_omega,
                                           sf, st, esph, E_star, G_star, beta, mu_s, mu_r, model, clip, dt, cL_f,
                                           cforce_f, ctorque_f, g0, g1, g2, pbuf, ibuf, drifted, cinertia_f,
                                           sx_build_f, cdisp, cbox_f, cclear, near_disp_f, wnext, near_keys)
                if drifted:
                    info[9] += 1
                    if _any_positive_column(near_keys, NEAR_LEFT):  # the rare clumps that turned fast
                        kick_drift_left(cpos, cquat, cvel, cL, cmass, cinertia, cforce, ctorque, dt, cw, cwn, csph,
                                        clump_start, soffset, sx, sx_build, cdisp, cbox)
            else:
                sphere_forces_kick_plain(sx, sr, smat, sclump, cpos, cquat, cvel, cw, cwn, csph, cmass, cinertia,
                                         tstart, tlist, pair_f, pair_tj, wall_start, wall_k, wht, whr, wact, wall_type,
                                         wall_body, wall_mat, wall_geom, body_rot, body_pivot0, body_pivot, body_vel,
                                         body_omega, sf, st, esph, E_star, G_star, beta, mu_s, mu_r, cohesion,
                                         restitution, model, clip, epsd_damping, dt, rolling_hist, alpha, vref, kappa,
                                         clump_start, cL, cforce, ctorque, g0, g1, g2)
        else:
            pair_forces(sx, sr, smat, sclump, cpos, cquat, cvel, cw, cwn, csph, cmass, cinertia, row_start, pair_j, ht,
                        hr, pair_f, pair_tj, sf, st, esph, E_star, G_star, beta, mu_s, mu_r, cohesion, restitution,
                        model, clip, epsd_damping, dt, rolling_hist, alpha, vref, kappa)
            sphere_forces_kick(sx, sr, smat, sclump, cpos, cquat, cvel, cw, cwn, csph, cmass, cinertia, tstart, tlist,
                               pair_f, pair_tj, wall_start, wall_k, wht, whr, wact, wall_type, wall_body, wall_mat,
                               wall_geom, body_rot, body_pivot0, body_pivot, body_vel, body_omega, sf, st, esph, E_star,
                               G_star, beta, mu_s, mu_r, cohesion, restitution, model, clip, epsd_damping, dt,
                               rolling_hist, alpha, vref, kappa, clump_start, cL, cforce, ctorque, g0, g1, g2)
        if prime:
            break
        info[0] += 1
        if (info[0] % check_interval) == 0 or k == nsteps - 1:
            lim = max_speed * max_speed
            for c in range(cpos.shape[0]):
                v2 = cvel[c, 0] * cvel[c, 0] + cvel[c, 1] * cvel[c, 1] + cvel[c, 2] * cvel[c, 2]
                if not (v2 == v2) or not (cpos[c, 0] == cpos[c, 0]) or not (cL[c, 0] == cL[c, 0]):
                    info[1] = NAN
                    if near >= 0:
                        whole_list(near, row_start, pair_j, pair_i, near_op, old_ht, ht, pair_f, pair_tj, tcount,
                                   tstart, tlist)
                    return
                if v2 > lim:
                    info[1] = RUNAWAY
                    if near >= 0:
                        whole_list(near, row_start, pair_j, pair_i, near_op, old_ht, ht, pair_f, pair_tj, tcount,
                                   tstart, tlist)
                    return
    if near >= 0:
        whole_list(near, row_start, pair_j, pair_i, near_op, old_ht, ht, pair_f, pair_tj, tcount, tstart, tlist)
    near_state[0] = margin
    info[1] = OK


# -- serial variants ----------------------------------------------------------------------
# Small systems (and the verification scenes) run faster without a parallel region per kernel:
# thread wake-up costs tens of µs per launch.  The serial variants are the same Python functions
# compiled with the serial flags (prange runs as range); each gets its own qualified name so that
# Numba's cache keeps the two compilations apart.

def _serial(dispatcher, replace=None):
    return clone(dispatcher, "_serial", replace)


def _serial_noalias(dispatcher):
    # the serial clone of a kernel written to vectorise, its arrays marked noalias as the parallel regions' are
    # (numba_config.noalias); forces._SERIAL: one thread, one row of scratch
    return noalias(_serial(dispatcher, {"_SERIAL": True}))


# The force kernels without the optional laws (forces._OPTIONAL), parallel and serial
pair_forces_plain = clone(pair_forces, "_plain", {"_OPTIONAL": False}, NJIT_PARALLEL)
sphere_forces_kick_plain = clone(sphere_forces_kick, "_plain", {"_OPTIONAL": False}, NJIT_PARALLEL)


_pair_scan_s = _serial(pair_scan)
_wall_scan_s = _serial(wall_scan)
_carry_history_s = _serial(carry_history)
rebuild_serial = _serial(rebuild, {"pair_scan": _pair_scan_s, "wall_scan": _wall_scan_s,
                                   "carry_history": _carry_history_s, "_ONE_PASS": True})
# the serial path calls no parallel kernel (a cached serial caller of a parallel kernel can crash when loaded from the
# cache by another process: numba/numba#8578, seen here when near_list called the parallel near_count)
near_list_serial = _serial(near_list, {"near_count": _serial(near_count), "near_fill": _serial(near_fill)})
run_steps_serial = _serial(run_steps, {
    "rebuild": rebuild_serial,
    "near_list": near_list_serial,
    "kick_drift_place": _serial(kick_drift_place),
    "kick_drift_place_spheres": _serial_noalias(kick_drift_place_spheres),
    "pair_forces_spheres": _serial_noalias(pair_forces_spheres),
    "sphere_forces_kick_spheres": _serial_noalias(sphere_forces_kick_spheres),
    "place_spheres": _serial(place_spheres),
    "pair_forces": _serial(pair_forces),
    "sphere_forces_kick": _serial(sphere_forces_kick),
    "pair_forces_plain": clone(pair_forces, "_plain_serial", {"_OPTIONAL": False}),
    "sphere_forces_kick_plain": clone(sphere_forces_kick, "_plain_serial", {"_OPTIONAL": False}),
})
