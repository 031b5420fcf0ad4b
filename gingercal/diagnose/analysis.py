"""The statistics of the diagnosis: statistics of repeats, response surfaces in an effect's parameter,
the re-fit on the calibration observations, held-out prediction, scores and their bootstrap.

Notation (docs/diagnose.md): statistic k of the study (the mean, and optionally the SD, of an
observation) has a measured value y_k with standard error σ_k; a model point gives a simulated
value with its standard error.  A candidate effect E with parameter s predicts
ŷ_k(s, Δθ) = g_k(s) + Σ_j J_kj Δθ_j, where g is a weighted polynomial (degree ≤ 2) through the
simulations at the effect's levels and J the finite-difference sensitivity to the re-fitted calibrated
parameters θ at the baseline.  The re-fit minimises
χ²_cal(s, Δθ) = Σ_{k∈cal} (y_k − ŷ_k)² / (σ_k² + se_k²) + Σ_j (Δθ_j / τ_j)², τ_j = prior × θ_j.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import optimize, stats

#: Bootstrap resamples for the standard error of a statistic of repeats.
STAT_BOOTSTRAP = 400
#: Δχ² of a 95 % profile-likelihood interval of one parameter.
DCHI2_95 = stats.chi2.ppf(0.95, 1)


@dataclass(frozen=True)
class StatDef:
    """Statistic ``kind`` ('mean', 'median', 'fraction' (of repeats beyond ``threshold``) or 'sd') of observation
    ``obs``."""

    obs: str
    kind: str
    role: str
    unit: str
    threshold: float | None = None

    @property
    def location(self) -> bool:
        """The observation's location statistic (mean, median or fraction), which the gap test decides on."""
        return self.kind != "sd"

    @property
    def label(self) -> str:
        if self.kind == "fraction":
            return f"{self.obs} (fraction > {self.threshold:g} {self.unit})"
        return self.obs if self.kind == "mean" else f"{self.obs} ({'SD' if self.kind == 'sd' else self.kind})"


def fraction_beyond(values: np.ndarray, threshold: float, noise: float = 0.0) -> tuple[float, float]:
    """The fraction of the finite ``values`` beyond ``threshold`` and its standard error.

    The SE is the Agresti-Coull one, sqrt(p~ (1 - p~) / (n + 4)) with p~ = (k + 2) / (n + 4): never zero, so
    a sample all on one side still carries its binomial uncertainty.  With measurement ``noise`` (SD, the
    observable's unit) each value counts with the probability that the bench would have seen it beyond the
    threshold, Φ((v - threshold) / noise): the fraction a noisy bench measures of these repeats.
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    n = v.size
    if n == 0:
        return math.nan, math.nan
    k = float(stats.norm.cdf((v - threshold) / noise).sum()) if noise > 0 else float(np.count_nonzero(v > threshold))
    pt = (k + 2.0) / (n + 4.0)
    return k / n, math.sqrt(pt * (1.0 - pt) / (n + 4.0))


def repeat_stats(values: np.ndarray, rng: np.random.Generator, b: int = STAT_BOOTSTRAP,
                 threshold: float | None = None, noise: float = 0.0) -> dict[str, float]:
    """Mean, median, SD and their standard errors (SD/√n; bootstrap for the median and the SD) of the finite
    ``values``; with a ``threshold``, also the fraction beyond it (:func:`fraction_beyond`, with the measurement
    ``noise``)."""
    if threshold is not None:
        f, se_f = fraction_beyond(values, threshold, noise)
        return repeat_stats(values, rng, b) | {"fraction": f, "se_fraction": se_f}
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    n = v.size
    if n == 0:
        return {"n": 0, "mean": math.nan, "se_mean": math.nan, "median": math.nan, "se_median": math.nan,
                "sd": math.nan, "se_sd": math.nan}
    if n == 1:
        return {"n": 1, "mean": float(v[0]), "se_mean": math.nan, "median": float(v[0]), "se_median": math.nan,
                "sd": math.nan, "se_sd": math.nan}
    idx = rng.integers(0, n, size=(b, n))
    bs = v[idx]
    # the SE of the mean is the normal-theory SD / sqrt(n): the bootstrap's is low by sqrt((n - 1) / n) and, from a
    # handful of repeats, noisier; the SD's SE has no such simple form and stays the bootstrap's
    return {"n": int(n), "mean": float(v.mean()), "se_mean": float(v.std(ddof=1) / math.sqrt(n)),
            "median": float(np.median(v)), "se_median": float(np.median(bs, axis=1).std(ddof=1)),
            "sd": float(v.std(ddof=1)), "se_sd": float(bs.std(axis=1, ddof=1).std(ddof=1))}


def summary_stats(mean: float, sd: float, n: int) -> dict[str, float]:
    """The same from a published mean, SD and n (normal-theory standard errors)."""
    return {"n": int(n), "mean": float(mean), "se_mean": float(sd / math.sqrt(n)), "sd": float(sd),
            "se_sd": float(sd / math.sqrt(2.0 * (n - 1)))}


def stat_vector(defs: Sequence[StatDef], per_obs: dict[str, dict[str, float]]) -> tuple[np.ndarray, np.ndarray]:
    """(values, standard errors) of ``defs`` from per-observation stats."""
    y = np.array([per_obs[d.obs][d.kind] for d in defs], dtype=np.float64)
    se = np.array([per_obs[d.obs]["se_" + d.kind] for d in defs], dtype=np.float64)
    return y, se


@dataclass
class Surface:
    """Per-statistic weighted polynomial in the (fit-scale) parameter u, with prediction standard errors."""

    coef: np.ndarray        # (S, d+1), highest power last
    cov: np.ndarray         # (S, d+1, d+1)
    lo: float
    hi: float
    misfit: np.ndarray | None = None   # (S,) SD of the polynomial's lack of fit beyond the noise (surrogate error)
    offset: np.ndarray | None = None   # (S,) correction measured by a simulation at a fitted point
    offset_se: np.ndarray | None = None

    def corrected(self, offset: np.ndarray, offset_se: np.ndarray) -> "Surface":
        """This surface shifted by the error a simulation measured at the fitted point; near that point its error is
        then the simulation's own, so the lack-of-fit term is dropped."""
        off = offset if self.offset is None else self.offset + offset
        return Surface(self.coef, self.cov, self.lo, self.hi, None, off, offset_se)

    @classmethod
    def fit(cls, u: np.ndarray, y: np.ndarray, se: np.ndarray, degree: int = 2) -> "Surface":
        """Fit every column of ``y`` (K, S) at levels ``u`` (K,), weights 1/se²; NaN levels left out per column.

        With more levels than coefficients, the residuals beyond what the simulation noise explains are the
        surrogate's own error (a response that is not quadratic in the parameter): its SD,
        sqrt(max(0, Σ r² / (K - d - 1) - mean se²)), is added to every prediction's standard error.
        """
        u = np.asarray(u, dtype=np.float64)
        k, s = y.shape
        d = min(degree, k - 1)
        coef = np.full((s, d + 1), np.nan)
        cov = np.zeros((s, d + 1, d + 1))
        misfit = np.zeros(s)
        scale = np.nanmax(np.abs(se), axis=0)
        for j in range(s):
            ok = np.isfinite(y[:, j]) & np.isfinite(se[:, j])
            dj = min(d, int(ok.sum()) - 1)
            if dj < 0:
                continue
            # a noise-free (deterministic) level still needs a finite weight
            floor = max(1e-12, 1e-6 * (scale[j] if np.isfinite(scale[j]) else 0.0), 1e-9 * np.nanmax(np.abs(y[:, j])))
            w = 1.0 / np.maximum(se[ok, j], floor) ** 2
            X = np.vander(u[ok], dj + 1, increasing=True)
            A = X.T @ (w[:, None] * X)
            try:
                C = np.linalg.inv(A)
            except np.linalg.LinAlgError:
                C = np.linalg.pinv(A)
            c = C @ (X.T @ (w * y[ok, j]))
            coef[j, : dj + 1] = c
            coef[j, dj + 1:] = 0.0
            cov[j, : dj + 1, : dj + 1] = C
            dof = int(ok.sum()) - dj - 1
            if dof > 0:
                r = y[ok, j] - X @ c
                misfit[j] = math.sqrt(max(0.0, float(np.sum(r ** 2)) / dof - float(np.mean(se[ok, j] ** 2))))
        return cls(coef, cov, float(u.min()), float(u.max()), misfit)

    def predict(self, u: float) -> tuple[np.ndarray, np.ndarray]:
        x = np.vander(np.array([u]), self.coef.shape[1], increasing=True)[0]
        y = self.coef @ x
        var = np.maximum(np.einsum("i,sij,j->s", x, self.cov, x), 0.0)
        if self.misfit is not None:
            var = var + self.misfit ** 2
        if self.offset is not None:
            y = y + self.offset
            var = var + self.offset_se ** 2
        return y, np.sqrt(var)


@dataclass(frozen=True)
class Linearisation:
    """Baseline statistics and their sensitivity to the re-fitted parameters.

    ``y0``/``se0`` (S,) at the calibrated θ; ``J``/``se_J`` (S, P) per unit of each parameter;
    ``theta0`` (P,), ``tau`` (P,) prior SDs, ``lower``/``upper`` (P,) bounds on Δθ.
    """

    y0: np.ndarray
    se0: np.ndarray
    J: np.ndarray
    se_J: np.ndarray
    theta0: np.ndarray
    tau: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


@dataclass
class Fit:
    """A candidate's re-fit on the calibration statistics and its prediction of all statistics."""

    name: str
    u: float | None                 # fitted parameter on the fit scale (None: the baseline)
    u_ci: tuple | None
    u_at_bound: bool
    dtheta: np.ndarray
    chi2_cal: float                 # at the optimum, with the prior term
    pred: np.ndarray                # (S,)
    pred_se: np.ndarray             # (S,)
    z: np.ndarray                   # (S,) standardised residual (y - pred) / sqrt(σ² + se²)
    chi2_hold: float
    chi2_all: float                 # calibration + hold-out statistics, no prior term
    profile: tuple = ()             # (u grid, chi2_cal) for plots
    n_params: int = 0


def var_floor(var: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Variances kept above (1e-6 |scale|)² + 1e-30: a statistic measured and simulated without any noise (a
    deterministic repeat) still gets a finite weight."""
    return np.maximum(var, (1e-6 * np.abs(np.nan_to_num(scale))) ** 2 + 1e-30)


def _refit(r: np.ndarray, var: np.ndarray, lin: Linearisation, cal: np.ndarray) -> tuple[np.ndarray, float]:
    """Δθ minimising the calibration χ² of residuals ``r`` (+ prior), within bounds; returns (Δθ, χ²)."""
    P = lin.J.shape[1]
    w = 1.0 / np.sqrt(var_floor(var[cal], r[cal]))
    if P == 0:
        return np.zeros(0), float(np.sum((r[cal] * w) ** 2))
    A = np.vstack([lin.J[cal] * w[:, None], np.diag(1.0 / lin.tau)])
    b = np.concatenate([r[cal] * w, np.zeros(P)])
    ok = np.all(np.isfinite(A), axis=1) & np.isfinite(b)
    res = optimize.lsq_linear(A[ok], b[ok], bounds=(lin.lower, lin.upper), method="bvls")
    return res.x, float(2.0 * res.cost)


def _predict(g: np.ndarray, g_se: np.ndarray, dtheta: np.ndarray, lin: Linearisation) -> tuple[np.ndarray, np.ndarray]:
    pred = g + lin.J @ dtheta
    se = np.sqrt(g_se ** 2 + (lin.se_J ** 2) @ (dtheta ** 2))
    return pred, se


def _profile_interval(us: np.ndarray, chis: np.ndarray, level: float, u_best: float) -> tuple[tuple, bool]:
    """Where the profile ``chis(us)`` crosses ``level`` on each side of its minimum (linear between grid points);
    a side that never crosses ends at the bound."""
    i = int(np.argmin(chis))
    lo_i = i
    while lo_i > 0 and chis[lo_i - 1] <= level:
        lo_i -= 1
    hi_i = i
    while hi_i < len(us) - 1 and chis[hi_i + 1] <= level:
        hi_i += 1

    def cross(a: int, b: int) -> float:  # between grid points a (inside) and b (outside)
        ca, cb = chis[a], chis[b]
        t = (level - ca) / (cb - ca) if cb != ca else 0.0
        return float(us[a] + t * (us[b] - us[a]))

    lo = cross(lo_i, lo_i - 1) if lo_i > 0 else float(us[0])
    hi = cross(hi_i, hi_i + 1) if hi_i < len(us) - 1 else float(us[-1])
    lo, hi = min(lo, u_best), max(hi, u_best)
    return (lo, hi), bool(lo_i == 0 or hi_i == len(us) - 1)


def fit_candidate(name: str, y: np.ndarray, sig: np.ndarray, cal: np.ndarray, lin: Linearisation,
                  surface: Surface | None, grid: int = 161, n_params: int = 1) -> Fit:
    """Re-fit a candidate (or the baseline, ``surface`` None) on the calibration statistics ``cal`` (bool mask)."""
    hold = ~cal
    if surface is None:
        g, g_se = lin.y0, lin.se0
        var = sig ** 2 + g_se ** 2
        dth, chi = _refit(y - g, var, lin, cal)
        u_best, ci, at_bound, prof = None, None, False, ()
    else:
        us = np.linspace(surface.lo, surface.hi, grid)
        chis, dths = np.empty(grid), []
        for i, u in enumerate(us):
            g, g_se = surface.predict(u)
            dth_i, chis[i] = _refit(y - g, sig ** 2 + g_se ** 2, lin, cal)
            dths.append(dth_i)
        i = int(np.argmin(chis))
        u_best = float(us[i])
        if 0 < i < grid - 1:  # parabola through the three grid points round the minimum
            c0, c1, c2 = chis[i - 1], chis[i], chis[i + 1]
            den = c0 - 2 * c1 + c2
            if den > 0:
                u_best = float(us[i] + 0.5 * (us[1] - us[0]) * (c0 - c2) / den)
        g, g_se = surface.predict(u_best)
        dth, chi = _refit(y - g, sig ** 2 + g_se ** 2, lin, cal)
        ci, at_bound = _profile_interval(us, chis, chi + DCHI2_95, u_best)
        prof = (us, chis)
    pred, pred_se = _predict(g, g_se, dth, lin)
    # a held-out prediction carries the uncertainty of the parameters fitted on the calibration statistics:
    # G Σ Gᵀ, G the prediction's gradient in (u, Δθ), Σ the inverse of the calibration fit's normal matrix
    if surface is None:
        G = lin.J
    else:
        h = 1e-3 * max(surface.hi - surface.lo, 1e-12)
        dg = (surface.predict(u_best + h)[0] - surface.predict(u_best - h)[0]) / (2 * h)
        G = np.column_stack([dg, lin.J])
    if G.shape[1]:
        w = 1.0 / np.sqrt(var_floor(sig[cal] ** 2 + pred_se[cal] ** 2, y[cal]))
        prior = np.zeros((lin.J.shape[1], G.shape[1]))
        prior[:, G.shape[1] - lin.J.shape[1]:] = np.diag(1.0 / lin.tau)
        Acal = np.vstack([np.nan_to_num(G[cal] * w[:, None]), prior])
        cov = np.linalg.pinv(Acal.T @ Acal)
        par_var = np.einsum("si,ij,sj->s", np.nan_to_num(G), cov, np.nan_to_num(G))
        pred_se = np.where(hold, np.sqrt(pred_se ** 2 + np.maximum(par_var, 0.0)), pred_se)
    z = (y - pred) / np.sqrt(var_floor(sig ** 2 + pred_se ** 2, y))
    fin = np.isfinite(z)
    return Fit(name, u_best, ci, at_bound, dth, chi, pred, pred_se, z,
               float(np.sum(z[hold & fin] ** 2)), float(np.sum(z[fin] ** 2)), prof, 0 if surface is None else n_params)


def score(fit: Fit, base: Fit, penalty: float = 2.0) -> float:
    """Calibration χ² improvement (AIC-penalised per added parameter) plus the held-out χ² improvement."""
    return (base.chi2_cal - fit.chi2_cal - penalty * fit.n_params) + (base.chi2_hold - fit.chi2_hold)


@dataclass
class Bootstrap:
    """Parametric bootstrap of the ranking: scores (B, C), fitted parameters (B, C), best index per draw."""

    scores: np.ndarray
    u: np.ndarray
    best: np.ndarray
    names: list = field(default_factory=list)

    def p_best(self) -> dict[str, float]:
        return {n: float(np.mean(self.best == i)) for i, n in enumerate(self.names)}

    def interval(self, i: int, level: float = 0.90) -> tuple[float, float]:
        q = (1 - level) / 2
        s = self.scores[:, i]
        s = s[np.isfinite(s)]
        return (float(np.quantile(s, q)), float(np.quantile(s, 1 - q))) if s.size else (math.nan, math.nan)


def bootstrap_ranking(y: np.ndarray, sig: np.ndarray, cal: np.ndarray, lin: Linearisation,
                      levels: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], n_params: dict[str, int],
                      rng: np.random.Generator, b: int = 200, grid: int = 41) -> Bootstrap:
    """Redraw the measured statistics, every simulated level and the sensitivities from their errors; re-fit and
    re-score every candidate.  ``levels[name] = (u (K,), Y (K, S), SE (K, S))``."""
    names = list(levels)
    C = len(names)
    scores = np.full((b, C), np.nan)
    us = np.full((b, C), np.nan)
    for t in range(b):
        ys = y + rng.standard_normal(y.shape) * np.nan_to_num(sig)
        lin_t = Linearisation(lin.y0 + rng.standard_normal(lin.y0.shape) * np.nan_to_num(lin.se0), lin.se0,
                              lin.J + rng.standard_normal(lin.J.shape) * np.nan_to_num(lin.se_J), lin.se_J,
                              lin.theta0, lin.tau, lin.lower, lin.upper)
        base = fit_candidate("baseline", ys, sig, cal, lin_t, None)
        for c, n in enumerate(names):
            u, Y, SE = levels[n]
            Yt = Y + rng.standard_normal(Y.shape) * np.nan_to_num(SE)
            f = fit_candidate(n, ys, sig, cal, lin_t, Surface.fit(u, Yt, SE), grid=grid, n_params=n_params[n])
            scores[t, c] = score(f, base)
            us[t, c] = f.u if f.u is not None else np.nan
    best = np.argmax(np.where(np.isfinite(scores), scores, -np.inf), axis=1) if C else np.zeros(b, dtype=int)
    return Bootstrap(scores, us, best, names)


@dataclass
class GapTest:
    """The gap test on the mean statistics (docs/diagnose.md, "The gap test").

    Attributes
    ----------
    n : int
        Mean statistics tested (calibration and held-out; the SD statistics are left out).
    chi2_base : float
        χ² of the re-fitted baseline on them, prior term included (dof ``n``: each prior term is a
        pseudo-observation, each re-fitted parameter takes one away).
    p_fit : float
        Its goodness-of-fit p-value, χ²_n.
    delta : dict
        Per candidate, the likelihood ratio Δχ² = χ²(effect off) − χ²(effect fitted), both re-fitted on the same
        mean statistics (nested: the effect at its off value is the baseline; 0 at worst).
    best : str or None
        The candidate of the largest Δχ².
    p_lrt : float
        Its p-value, Bonferroni over the candidates: min(1, m · P(χ²₁ > Δχ²_max)).
    p : float
        The gap's p-value: min(1, 2 · min(p_fit, p_lrt)) (Bonferroni over the two tests).
    fits : dict
        Per candidate, its re-fit on the mean statistics (its ``chi2_cal`` includes the prior).
    base : Fit
    """

    n: int
    chi2_base: float
    p_fit: float
    delta: dict
    best: str | None
    p_lrt: float
    p: float
    fits: dict
    base: Fit

    def p_candidate_fit(self, name: str) -> float:
        """Goodness of fit of candidate ``name`` on the mean statistics: P(χ²_{n−1} > its χ²)."""
        return chi2_p(self.fits[name].chi2_cal, self.n - 1)

    def to_json(self) -> dict:
        return {"statistics": self.n, "chi2_baseline": self.chi2_base, "p_fit": self.p_fit,
                "delta_chi2": dict(self.delta), "best": self.best, "p_lrt": self.p_lrt, "p": self.p,
                "candidates": len(self.delta)}


def gap_test(y: np.ndarray, sig: np.ndarray, means: np.ndarray, lin: Linearisation, surfaces: dict[str, Surface],
             offs: dict[str, float | None], grid: int = 161) -> GapTest:
    """Is there a gap beyond the noise? Two tests on the mean statistics (``means``, bool mask), both after the
    calibrated parameters are re-fitted under their prior:

    1. the likelihood-ratio test of the best candidate: Δχ² between the candidate at its off value (its surface
       there; the re-fitted baseline for a candidate without an off value) and at its fitted value, against χ²₁,
       Bonferroni-corrected over the candidates (conservative for a parameter on its bound, where the null
       distribution is ½χ²₀ + ½χ²₁);
    2. the goodness of fit of the re-fitted baseline, χ² against χ²_n: a gap that no candidate's direction
       captures (an out-of-library mechanism) still shows here.

    ``offs[name]`` is the candidate's off value on the fit scale (None: no value of its parameter is the baseline).
    """
    means = np.asarray(means, dtype=bool)
    n = int(np.sum(means & np.isfinite(y)))
    base = fit_candidate("baseline", y, sig, means, lin, None)
    delta, fits = {}, {}
    for name, sf in surfaces.items():
        f = fit_candidate(name, y, sig, means, lin, sf, grid=grid)
        u0 = offs.get(name)
        if u0 is None:
            c0 = base.chi2_cal
        else:
            g, g_se = sf.predict(float(u0))
            c0 = _refit(y - g, sig ** 2 + g_se ** 2, lin, means)[1]
        delta[name] = max(0.0, float(c0 - f.chi2_cal))
        fits[name] = f
    p_fit = chi2_p(base.chi2_cal, n)
    best = max(delta, key=lambda k: delta[k]) if delta else None
    p_lrt = min(1.0, len(delta) * float(stats.chi2.sf(delta[best], 1))) if best is not None else 1.0
    return GapTest(n, base.chi2_cal, p_fit, delta, best, p_lrt, min(1.0, 2.0 * min(p_fit, p_lrt)), fits, base)


def chi2_p(chi2: float, dof: int) -> float:
    """Upper-tail p-value of χ² with ``dof`` degrees of freedom (1.0 when dof < 1)."""
    return float(stats.chi2.sf(chi2, dof)) if dof >= 1 else 1.0


def localise(measured: np.ndarray, simulated: np.ndarray, rng: np.random.Generator,
             quantiles=(0.1, 0.25, 0.5, 0.75, 0.9), b: int = 400) -> dict:
    """Where within a distribution two samples differ: quantile differences with bootstrap 95 % intervals, the
    spread ratio with its F-test, and the two-sample Kolmogorov–Smirnov test."""
    m = measured[np.isfinite(measured)]
    s = simulated[np.isfinite(simulated)]
    if m.size < 3 or s.size < 3:
        return {}
    qs = np.array(quantiles)
    bm = np.quantile(m[rng.integers(0, m.size, (b, m.size))], qs, axis=1)
    bsim = np.quantile(s[rng.integers(0, s.size, (b, s.size))], qs, axis=1)
    diff = bsim - bm
    lo, hi = np.quantile(diff, 0.025, axis=1), np.quantile(diff, 0.975, axis=1)
    d = np.quantile(s, qs) - np.quantile(m, qs)
    vm, vs = m.var(ddof=1), s.var(ddof=1)
    ratio = math.sqrt(vs / vm) if vm > 0 else math.inf
    f = vs / vm if vm > 0 else math.inf
    p_f = float(2 * min(stats.f.sf(f, s.size - 1, m.size - 1), stats.f.cdf(f, s.size - 1, m.size - 1))) if vm > 0 else 0.0
    ks = stats.ks_2samp(s, m)
    return {"quantiles": [float(q) for q in qs], "measured_quantiles": np.quantile(m, qs).tolist(),
            "simulated_quantiles": np.quantile(s, qs).tolist(), "difference": d.tolist(),
            "difference_ci95": [[float(a), float(c)] for a, c in zip(lo, hi)],
            "differs": [bool(a > 0 or c < 0) for a, c in zip(lo, hi)],
            "spread_ratio": ratio, "spread_p": p_f, "ks_statistic": float(ks.statistic), "ks_p": float(ks.pvalue)}


__all__ = ["Bootstrap", "Fit", "GapTest", "Linearisation", "StatDef", "Surface", "bootstrap_ranking", "chi2_p",
           "fit_candidate", "fraction_beyond", "gap_test", "localise", "repeat_stats", "score", "stat_vector",
           "summary_stats"]
