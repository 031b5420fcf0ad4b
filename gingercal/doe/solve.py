"""Numeric solve of a fitted response surface: desirability, seeded multi-start search, the solution set
(the target's iso-surface inside the bounds) and the recommended, most robust point."""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from scipy import optimize, stats
from scipy.stats import qmc

from gingercal.doe.fit import RsmFit
from gingercal.doe.regression import ModelFit
from gingercal.errors import InputError
from gingercal.tolerances import CONFIDENCE_LEVEL

log = logging.getLogger(__name__)

#: A point reaches the target when |ŷ − T| is at most this fraction of the observed response range.
TARGET_TOL_REL = 1e-4

#: Two solutions closer than this (Euclidean, coded units) count as the same.
DISTINCT_CODED = 0.1


@dataclass(frozen=True)
class Goal:
    """``kind`` is ``target``, ``minimise`` or ``maximise``; ``target`` is T for a target goal;
    ``lower``/``upper`` are the desirability limits L, U (default: the observed response range,
    widened to include T)."""

    kind: str
    target: float | None = None
    lower: float | None = None
    upper: float | None = None


def desirability(yhat: np.ndarray, goal: Goal, lower: float, upper: float) -> np.ndarray:
    """Derringer & Suich (1980) desirability of predictions, weight 1.

    target: rises linearly from 0 at L to 1 at T, falls to 0 at U; maximise:
    (ŷ − L)/(U − L); minimise: (U − ŷ)/(U − L); clipped to [0, 1].
    """
    y = np.asarray(yhat, dtype=np.float64)
    if goal.kind == "maximise":
        d = (y - lower) / (upper - lower)
    elif goal.kind == "minimise":
        d = (upper - y) / (upper - lower)
    else:
        T = goal.target
        with np.errstate(divide="ignore", invalid="ignore"):
            lo = np.where(T > lower, (y - lower) / (T - lower), np.where(y >= T, 1.0, 0.0))
            hi = np.where(upper > T, (upper - y) / (upper - T), np.where(y <= T, 1.0, 0.0))
        d = np.where(y <= T, lo, hi)
    return np.clip(d, 0.0, 1.0)


def _bounds_coded(fit: RsmFit, bounds: Mapping[str, tuple[float, float]] | None) -> np.ndarray:
    b = np.tile([-1.0, 1.0], (len(fit.names), 1))
    for name, (lo, hi) in (bounds or {}).items():
        if name not in fit.names:
            raise InputError(f"--bounds {name!r}: not a factor; factors are {', '.join(fit.names)}")
        if not lo < hi:
            raise InputError(f"--bounds {name}={lo}:{hi}: expected low < high")
        j = fit.names.index(name)
        b[j] = sorted(((lo - fit.centre[j]) / fit.half[j], (hi - fit.centre[j]) / fit.half[j]))
    return b


def _project(m: ModelFit, x: np.ndarray, T: float, box: np.ndarray, iters: int = 30) -> np.ndarray:
    """Damped Newton steps x ← x − t (ŷ − T) ∇ŷ / |∇ŷ|², clipped to the box, moving (m, k) points onto ŷ = T.

    A step is kept only where it brings ŷ closer to T (t halves up to 8 times), so a
    point near a stationary point, where the full step is huge, is not thrown away.
    """
    x = x.copy()
    r = m.predict(x) - T
    for _ in range(iters):
        g = m.gradient(x)
        g2 = (g**2).sum(axis=1)
        step = np.where(g2[:, None] > 0, r[:, None] * g / np.where(g2 > 0, g2, 1.0)[:, None], 0.0)
        todo = np.ones(len(x), dtype=bool)
        t = 1.0
        for _ in range(9):
            cand = np.clip(x - t * step, box[:, 0], box[:, 1])
            rc = m.predict(cand) - T
            better = todo & (np.abs(rc) < np.abs(r))
            x[better], r[better] = cand[better], rc[better]
            todo &= ~better
            if not todo.any():
                break
            t *= 0.5
    return x


def sensitivity(m: ModelFit, x: np.ndarray, delta: float) -> np.ndarray:
    """(m,) largest |ŷ(x + δ·s) − ŷ(x)| over the 2^k sign vectors s: the predicted change when every
    factor is perturbed by ±``delta`` (coded units) at once."""
    x = np.atleast_2d(x)
    k = x.shape[1]
    y0 = m.predict(x)
    worst = np.zeros(len(x))
    for s in itertools.product((-1.0, 1.0), repeat=k):
        worst = np.maximum(worst, np.abs(m.predict(x + delta * np.array(s)) - y0))
    return worst


def reachable_range(m, box: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, float]:
    """The smallest and largest prediction of ``m`` inside ``box`` ((k, 2) coded bounds): L-BFGS-B from each
    of the (s, k) starts ``x0`` (and the box's centre), both ways.  Returns ``(x_min, y_min, x_max, y_max)``."""
    starts = np.vstack([x0, 0.5 * (box[:, 0] + box[:, 1])])
    best = {}
    for sgn in (1.0, -1.0):
        def f(z, sgn=sgn):
            return sgn * m.predict(z[None, :])[0], sgn * m.gradient(z[None, :])[0]
        xs = []
        for z0 in starts:
            res = optimize.minimize(f, z0, jac=True, method="L-BFGS-B", bounds=box)
            xs.append(np.clip(res.x, box[:, 0], box[:, 1]))
        xs = np.vstack([np.array(xs), starts])
        ys = m.predict(xs)
        i = int(np.argmin(sgn * ys))
        best[sgn] = (xs[i], float(ys[i]))
    return best[1.0][0], best[1.0][1], best[-1.0][0], best[-1.0][1]


def plausible_region(fit, m, pts: np.ndarray, T: float) -> dict[str, Any]:
    """The parameter uncertainty the model leaves: of the (s, k) coded points ``pts`` sampled uniformly in the
    bounds, those where T lies inside the 95 % confidence interval of the model's mean, |ŷ − T| ≤ q · se(ŷ)
    (q Student's t on the residual df, normal for a GP).

    Returns ``{"fraction"`` (of the bounds' volume), ``"n"``, ``"n_sampled"``, ``"factor_ranges"`` (name ->
    [min, max] over those points, actual units; None where there are none)``}``.
    """
    df = m.df_resid
    q = stats.norm.ppf(0.5 + CONFIDENCE_LEVEL / 2) if not np.isfinite(df) else stats.t.ppf(0.5 + CONFIDENCE_LEVEL / 2, df)
    ok = np.abs(m.predict(pts) - T) <= q * m.prediction_se(pts)
    a = fit.to_actual(pts[ok])
    return {"fraction": float(ok.mean()), "n": int(ok.sum()), "n_sampled": int(len(pts)),
            "factor_ranges": {n: ([float(a[:, j].min()), float(a[:, j].max())] if len(a) else None)
                              for j, n in enumerate(fit.names)}}


def solve(fit: RsmFit, goal: Goal, which: str = "full", bounds: Mapping[str, tuple[float, float]] | None = None,
          starts: int = 64, seed: int = 0, set_size: int = 2000, perturbation: float = 0.025) -> dict[str, Any]:
    """Solve the fitted model for a goal inside the bounds.

    Parameters
    ----------
    fit
        The result of :func:`gingercal.doe.fit.fit_results`.
    goal
        Target T, or minimise / maximise.
    which
        ``full`` or ``reduced`` model.
    bounds
        name -> (low, high) in actual units; default the design box (coded ±1).
    starts
        Seeded multi-start count of the L-BFGS-B search.
    set_size
        Sobol points projected onto the iso-surface ŷ = T to sample the solution set.
    perturbation
        Robustness perturbation as a fraction of each factor's low–high range
        (0.025 = ±2.5 %, i.e. ±0.05 coded).

    Returns
    -------
    dict
        ``feasible``, ``solution`` ({factors, coded, predicted, prediction_interval,
        confidence_interval, prediction_se, prediction_se_new, desirability, sensitivity}),
        ``solutions`` (distinct optima of the multi-start search), ``solution_set`` ({coded,
        actual, predicted, sensitivity, prediction_se, prediction_se_new} lists; target goals
        only), ``rule`` (how the recommended point was chosen), ``reachable`` ([min, max] of the
        model inside the bounds; target goals), ``plausible`` (:func:`plausible_region`: where
        the model cannot tell the target from its mean; target goals with a set) and, when the target is out of reach,
        ``nearest`` and a one-line ``message``.

    ``fit`` may also be a :class:`gingercal.doe.gp.GpFit`: the solve asks of the model only
    ``predict``, ``gradient``, ``prediction_se`` and ``df_resid``.

    The recommended point of a target goal is the point of the solution set
    (and of the search's optima) reaching the target with the smallest
    ``sensitivity``: the smallest predicted change for a ±perturbation of all
    factors together, i.e. the most robust to parameter error.
    """
    if goal.kind not in ("target", "minimise", "maximise"):
        raise InputError(f"goal {goal.kind!r}: expected target, minimise or maximise")
    if goal.kind == "target" and (goal.target is None or not np.isfinite(goal.target)):
        raise InputError("--target: expected a finite number")
    if starts < 1 or set_size < 0:
        raise InputError(f"starts {starts} / set size {set_size}: expected starts ≥ 1 and set size ≥ 0")
    m = fit.model(which)
    box = _bounds_coded(fit, bounds)
    k = len(fit.names)
    L = goal.lower if goal.lower is not None else float(fit.y.min())
    U = goal.upper if goal.upper is not None else float(fit.y.max())
    if goal.kind == "target":
        L, U = min(L, goal.target), max(U, goal.target)
    scale = (U - L) if U > L else 1.0
    T = goal.target

    def obj(z):
        yh = m.predict(z[None, :])[0]
        g = m.gradient(z[None, :])[0]
        if goal.kind == "target":
            r = (yh - T) / scale
            return r * r, 2 * r * g / scale
        sgn = -1.0 if goal.kind == "maximise" else 1.0
        return sgn * yh / scale, sgn * g / scale

    rng = np.random.default_rng(seed)
    x0 = box[:, 0] + rng.random((starts, k)) * (box[:, 1] - box[:, 0])
    found = []
    for z0 in x0:
        res = optimize.minimize(obj, z0, jac=True, method="L-BFGS-B", bounds=box)
        found.append(np.clip(res.x, box[:, 0], box[:, 1]))
    found = np.array(found)
    if goal.kind == "target":
        found = _project(m, found, T, box)
    delta = 2.0 * perturbation
    tol = TARGET_TOL_REL * scale

    def describe(z: np.ndarray) -> dict[str, Any]:
        z = np.atleast_2d(z)
        yh = float(m.predict(z)[0])
        df = m.df_resid
        tq = stats.t.ppf(0.5 + CONFIDENCE_LEVEL / 2, df)
        se_new = float(m.prediction_se(z, new_observation=True)[0])
        se_mean = float(m.prediction_se(z)[0])
        actual = fit.to_actual(z[0])
        return {
            "factors": {n: float(a) for n, a in zip(fit.names, actual)},
            "coded": {n: float(c) for n, c in zip(fit.names, z[0])},
            "predicted": yh,
            "prediction_interval": [yh - tq * se_new, yh + tq * se_new],
            "confidence_interval": [yh - tq * se_mean, yh + tq * se_mean],
            "prediction_se": se_mean,
            "prediction_se_new": se_new,
            "desirability": float(desirability(np.array([yh]), goal, L, U)[0]),
            "sensitivity": float(sensitivity(m, z, delta)[0]),
        }

    yf = m.predict(found)
    sens = sensitivity(m, found, delta)
    if goal.kind == "target":
        key = np.lexsort((sens, np.abs(yf - T)))
    else:
        key = np.argsort(-desirability(yf, goal, L, U), kind="stable")
    distinct: list[np.ndarray] = []
    for i in key:
        if all(np.linalg.norm(found[i] - d) > DISTINCT_CODED for d in distinct):
            distinct.append(found[i])
    solutions = [describe(z) for z in distinct[:20]]
    out: dict[str, Any] = {
        "goal": {"kind": goal.kind, "target": T, "lower": L, "upper": U},
        "model": which,
        "bounds": {n: [float(lo), float(hi)] for n, lo, hi in zip(fit.names, fit.to_actual(box[:, 0]),
                                                                    fit.to_actual(box[:, 1]))},
        "starts": starts, "seed": seed, "perturbation": perturbation,
        # what a later step needs to rebuild any interval: the t quantile's df (None: ∞, normal) and σ² of one
        # new observation (prediction_se_new² = prediction_se² + noise_var)
        "interval_df": m.df_resid if np.isfinite(m.df_resid) else None, "noise_var": float(m.noise_var),
        "solutions": solutions,
    }
    if goal.kind != "target":
        best = distinct[0]
        out.update(feasible=True, solution=describe(best),
                   rule="the multi-start optimum with the highest desirability")
        return out
    reach = np.abs(yf - T) <= tol
    x_lo, y_lo, x_hi, y_hi = reachable_range(m, box, x0[: min(len(x0), 16)])
    if yf.min() < y_lo:
        x_lo, y_lo = found[int(np.argmin(yf))], float(yf.min())
    if yf.max() > y_hi:
        x_hi, y_hi = found[int(np.argmax(yf))], float(yf.max())
    out["reachable"] = [y_lo, y_hi]
    if not reach.any() and y_lo <= T <= y_hi:
        # the search missed a target inside the range: the segment between the extremes crosses ŷ = T
        # (the box is convex, ŷ continuous), so bisect along it
        seg = lambda t: float(m.predict((x_lo + t * (x_hi - x_lo))[None, :])[0]) - T  # noqa: E731
        t = optimize.brentq(seg, 0.0, 1.0, xtol=1e-14) if seg(0.0) * seg(1.0) < 0 else (0.0 if seg(0.0) == 0 else 1.0)
        found = np.vstack([found, x_lo + t * (x_hi - x_lo)])
        yf = m.predict(found)
        reach = np.abs(yf - T) <= tol
    if not reach.any():
        # the nearest reachable value is an extreme of the model over the box
        cands = np.vstack([found, x_lo, x_hi])
        nearest = cands[int(np.argmin(np.abs(m.predict(cands) - T)))]
        nd = describe(nearest)
        at = ", ".join(f"{n}={v:.4g}" for n, v in nd["factors"].items())
        out.update(feasible=False, nearest=nd, solution=nd, solution_set=None,
                   rule="target not reachable inside the bounds: the point whose prediction is nearest the target",
                   message=(f"target {T:g} is outside what the model reaches inside the bounds, "
                            f"{y_lo:.6g} to {y_hi:.6g} (nearest: {at} predicts {nd['predicted']:.6g}); "
                            "give a target in that range or widen --bounds"))
        return out
    pts = found[reach]
    if set_size > 0:
        sob = qmc.Sobol(d=k, scramble=True, rng=np.random.default_rng(seed)).random_base2(int(np.ceil(np.log2(set_size))))
        box_pts = box[:, 0] + sob * (box[:, 1] - box[:, 0])
        out["plausible"] = plausible_region(fit, m, box_pts, T)
        cand = _project(m, box_pts, T, box)
        ok = np.abs(m.predict(cand) - T) <= tol
        pts = np.vstack([pts, cand[ok]])
    s = sensitivity(m, pts, delta)
    se = m.prediction_se(pts)
    se_new = m.prediction_se(pts, new_observation=True)
    best = pts[np.lexsort((se, s))[0]]
    out.update(
        feasible=True,
        solution=describe(best),
        rule=(f"of the {len(pts)} points found on the iso-surface ŷ = {T:g} inside the bounds, the one with the "
              f"smallest predicted change when every factor moves by ±{100 * perturbation:g} % of its range "
              "(ties: smallest prediction standard error)"),
        solution_set={
            "n": int(len(pts)),
            "coded": pts.tolist(),
            "actual": fit.to_actual(pts).tolist(),
            "predicted": m.predict(pts).tolist(),
            "sensitivity": s.tolist(),
            "prediction_se": se.tolist(),
            "prediction_se_new": se_new.tolist(),
        },
    )
    return out
