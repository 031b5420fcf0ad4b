"""Least-squares response-surface models in coded units: fit, statistics, diagnostics, backward elimination."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import stats

from gingercal.doe import anova
from gingercal.doe.terms import Term, model_matrix, removable, term_name
from gingercal.errors import InputError
from gingercal.tolerances import CONFIDENCE_LEVEL

#: Relative size of a QR diagonal entry below which a column counts as aliased.
RANK_TOL = 1e-9


@dataclass
class LeastSquares:
    """An OLS fit of y on X by Householder QR.

    Attributes
    ----------
    beta : (p,) float64
    xtx_inv : (p, p) float64, (XᵀX)⁻¹
    fitted, resid, leverage : (n,) float64
    sse : float, residual sum of squares
    df_resid : int, n − p
    """

    beta: np.ndarray
    xtx_inv: np.ndarray
    fitted: np.ndarray
    resid: np.ndarray
    leverage: np.ndarray
    sse: float
    df_resid: int


def column_rank(X: np.ndarray) -> int:
    """Numerical rank of X (columns scaled to unit norm first, so units do not matter)."""
    norms = np.linalg.norm(X, axis=0)
    norms[norms == 0] = 1.0
    s = np.linalg.svd(X / norms, compute_uv=False)
    return int(np.sum(s > RANK_TOL * max(X.shape) * (s[0] if len(s) else 1.0)))


def projection_sse(X: np.ndarray, y: np.ndarray) -> tuple[float, int]:
    """Residual SS of y projected on the column space of X (aliased columns allowed) and that space's rank."""
    r = column_rank(X)
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    e = y - X @ beta
    return float(e @ e), r


def least_squares(X: np.ndarray, y: np.ndarray, names: Sequence[str] | None = None) -> LeastSquares:
    """OLS by QR.

    Raises
    ------
    InputError
        If X has fewer rows than columns or is rank deficient (aliased terms),
        naming the first aliased term when ``names`` are given.
    """
    n, p = X.shape
    if n < p:
        raise InputError(f"model: {p} terms but only {n} runs; expected at least {p} runs (use a smaller model or more runs)")
    if column_rank(X) < p:
        bad = None
        for j in range(1, p + 1):
            if column_rank(X[:, :j]) < j:
                bad = j - 1
                break
        which = f" (term {names[bad]!r} is aliased with the terms before it)" if names is not None and bad is not None else ""
        raise InputError(f"model: the design is singular for this model{which}; expected independent model columns")
    Q, R = np.linalg.qr(X, mode="reduced")
    beta = np.linalg.solve(R, Q.T @ y)
    Rinv = np.linalg.solve(R, np.eye(p))
    xtx_inv = Rinv @ Rinv.T
    fitted = X @ beta
    resid = y - fitted
    leverage = np.einsum("ij,ij->i", Q, Q)
    return LeastSquares(beta, xtx_inv, fitted, resid, leverage, float(resid @ resid), n - p)


@dataclass
class ModelFit:
    """A fitted polynomial in coded units, with its ANOVA, statistics and diagnostics.

    ``x`` is (n, k) coded levels, ``y`` (n,) responses; ``terms`` the exponent
    tuples of the model, ``names`` the factor names.  All statistics follow
    Design-Expert's definitions (see docs/optimise.md).
    """

    names: tuple[str, ...]
    terms: list[Term]
    x: np.ndarray
    y: np.ndarray
    ls: LeastSquares
    anova: dict[str, dict[str, float | None]] = field(default_factory=dict)
    stats: dict[str, float | None] = field(default_factory=dict)
    coefficients: list[dict] = field(default_factory=list)

    @property
    def term_names(self) -> list[str]:
        return [term_name(t, self.names) for t in self.terms]

    @property
    def mse(self) -> float:
        return self.ls.sse / self.ls.df_resid if self.ls.df_resid > 0 else float("nan")

    @property
    def df_resid(self) -> int:
        """Residual degrees of freedom, those of the t quantile of every interval."""
        return self.ls.df_resid

    @property
    def noise_var(self) -> float:
        """Variance of one new observation about the true mean: the residual mean square σ̂²."""
        return self.mse

    def predict(self, x: np.ndarray) -> np.ndarray:
        """(m,) predictions at (m, k) coded points."""
        return model_matrix(np.atleast_2d(x), self.terms) @ self.ls.beta

    def prediction_se(self, x: np.ndarray, new_observation: bool = False) -> np.ndarray:
        """(m,) standard error of the mean prediction (or of a new observation) at (m, k) coded points."""
        F = model_matrix(np.atleast_2d(x), self.terms)
        v = np.einsum("ij,jk,ik->i", F, self.ls.xtx_inv, F)
        return np.sqrt(self.mse * (v + (1.0 if new_observation else 0.0)))

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """(m, k) gradient of the prediction in coded units at (m, k) coded points."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        g = np.zeros_like(x)
        for b, t in zip(self.ls.beta, self.terms):
            for i, e in enumerate(t):
                if e:
                    d = np.full(x.shape[0], b * e)
                    for j, ej in enumerate(t):
                        p = ej - 1 if j == i else ej
                        if p:
                            d = d * x[:, j] ** p
                    g[:, i] += d
        return g

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Per-run residuals, leverage, internally and externally studentised residuals, Cook's distance."""
        n, p = len(self.y), len(self.terms)
        e, h = self.ls.resid, self.ls.leverage
        mse = self.mse
        with np.errstate(divide="ignore", invalid="ignore"):
            one_h = np.where(h < 1 - 1e-10, 1 - h, np.nan)
            r_int = e / np.sqrt(mse * one_h)
            df = n - p - 1
            s2_i = ((n - p) * mse - e**2 / one_h) / df if df > 0 else np.full(n, np.nan)
            r_ext = e / np.sqrt(s2_i * one_h)
            cooks = r_int**2 * h / (p * one_h)
        return {
            "actual": self.y, "predicted": self.ls.fitted, "residual": e, "leverage": h,
            "studentised_internal": r_int, "studentised_external": r_ext, "cooks_distance": cooks,
        }


def fit_model(x: np.ndarray, y: np.ndarray, terms: Sequence[Term], names: Sequence[str],
              centre: np.ndarray, half: np.ndarray) -> ModelFit:
    """Fit ``terms`` to (x, y) and compute the ANOVA (Type III partial SS), statistics and coefficients.

    ``centre`` and ``half`` (k,) give the coding x_coded = (x_actual − centre) / half,
    used to report the coefficients in actual units.
    """
    terms = list(terms)
    if any(terms[0]):
        raise InputError("model: the first term must be the intercept")
    names = tuple(names)
    tnames = [term_name(t, names) for t in terms]
    X = model_matrix(x, terms)
    ls = least_squares(X, y, tnames)
    fit = ModelFit(names, terms, np.asarray(x, float), np.asarray(y, float), ls)
    fit.anova = anova.anova_table(X, y, ls.sse, tnames, x)
    fit.stats = _statistics(fit)
    fit.coefficients = _coefficients(fit, centre, half)
    return fit


def _statistics(fit: ModelFit) -> dict[str, float | None]:
    y, ls = fit.y, fit.ls
    n, p = len(y), len(fit.terms)
    sst = float(((y - y.mean()) ** 2).sum())
    mse = fit.mse
    with np.errstate(divide="ignore", invalid="ignore"):
        press_terms = (ls.resid / (1.0 - ls.leverage)) ** 2
    press = float(press_terms.sum()) if np.all(ls.leverage < 1 - 1e-10) else None
    sd = float(np.sqrt(mse)) if np.isfinite(mse) else None
    rng = float(ls.fitted.max() - ls.fitted.min())
    # Design-Expert: adequate precision = range of predictions / sqrt(mean prediction variance), V̄ = p σ² / n
    adeq = rng / np.sqrt(p * mse / n) if np.isfinite(mse) and mse > 0 else None
    return {
        "n": n, "p": p, "df_resid": ls.df_resid,
        "std_dev": sd, "mean": float(y.mean()),
        "cv_percent": 100.0 * sd / abs(float(y.mean())) if sd is not None and y.mean() != 0 else None,
        "r2": 1.0 - ls.sse / sst if sst > 0 else None,
        "adj_r2": 1.0 - mse / (sst / (n - 1)) if sst > 0 and np.isfinite(mse) else None,
        "pred_r2": 1.0 - press / sst if press is not None and sst > 0 else None,
        "press": press, "adeq_precision": adeq,
    }


def _coefficients(fit: ModelFit, centre: np.ndarray, half: np.ndarray) -> list[dict]:
    from gingercal.doe.terms import coded_to_actual

    ls = fit.ls
    mse = fit.mse
    df = ls.df_resid
    tq = stats.t.ppf(0.5 + CONFIDENCE_LEVEL / 2, df) if df > 0 else float("nan")
    cov = ls.xtx_inv * mse
    se = np.sqrt(np.diag(cov))
    X = model_matrix(fit.x, fit.terms)
    vif = _vif(X)
    actual_terms, T = coded_to_actual(fit.terms, centre, half)
    gamma = T @ ls.beta
    cov_a = T @ cov @ T.T
    se_a = np.sqrt(np.clip(np.diag(cov_a), 0, None))
    rows = []
    for j, t in enumerate(fit.terms):
        tval = ls.beta[j] / se[j] if se[j] > 0 else float("nan")
        rows.append({
            "term": term_name(t, fit.names), "coded": float(ls.beta[j]), "se": float(se[j]),
            "ci95": [float(ls.beta[j] - tq * se[j]), float(ls.beta[j] + tq * se[j])],
            "t": float(tval), "p": float(2 * stats.t.sf(abs(tval), df)) if df > 0 else None,
            "vif": vif[j],
        })
    by_name = {r["term"]: r for r in rows}
    for i, u in enumerate(actual_terms):
        name = term_name(u, fit.names)
        row = by_name.get(name)
        if row is None:  # a monomial only the expansion of a non-hierarchical model creates
            row = {"term": name, "coded": 0.0, "se": None, "ci95": None, "t": None, "p": None, "vif": None}
            rows.append(row)
            by_name[name] = row
        row["actual"] = float(gamma[i])
        row["actual_se"] = float(se_a[i])
        row["actual_ci95"] = [float(gamma[i] - tq * se_a[i]), float(gamma[i] + tq * se_a[i])]
    return rows


def _vif(X: np.ndarray) -> list[float | None]:
    """Variance inflation factors of the non-intercept columns (None for the intercept)."""
    Z = X[:, 1:] - X[:, 1:].mean(axis=0)
    if Z.shape[1] == 0:
        return [None]
    S = Z.T @ Z
    try:
        Sinv = np.linalg.inv(S)
    except np.linalg.LinAlgError:
        return [None] * X.shape[1]
    return [None] + [float(v) for v in np.diag(Sinv) * np.diag(S)]


def backward_eliminate(x: np.ndarray, y: np.ndarray, terms: Sequence[Term], names: Sequence[str],
                       centre: np.ndarray, half: np.ndarray, alpha: float = 0.1) -> tuple[ModelFit, list[str]]:
    """Backward elimination keeping the hierarchy.

    Repeatedly drop, among the terms no remaining term contains, the one with
    the largest partial-F p-value above ``alpha``; refit; stop when every
    removable term has p ≤ alpha.  Returns the reduced fit and the removed
    term names in removal order.
    """
    if not 0 < alpha < 1:
        raise InputError(f"--alpha {alpha!r}: expected a probability in (0, 1)")
    current = list(terms)
    removed: list[str] = []
    fit = fit_model(x, y, current, names, centre, half)
    while True:
        cands = removable(current)
        if not cands or fit.ls.df_resid <= 0:
            return fit, removed
        pvals = {t: fit.anova[term_name(t, names)]["p"] for t in cands}
        worst = max(cands, key=lambda t: -1.0 if pvals[t] is None else pvals[t])
        pw = pvals[worst]
        if pw is None or pw <= alpha:
            return fit, removed
        current.remove(worst)
        removed.append(term_name(worst, names))
        fit = fit_model(x, y, current, names, centre, half)
