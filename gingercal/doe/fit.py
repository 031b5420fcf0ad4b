"""``optimise fit``: read a results CSV, code the factors, pick the model order, fit full and reduced models."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from gingercal.doe.anova import fit_summary
from gingercal.doe.factors import unique_names
from gingercal.doe.regression import ModelFit, backward_eliminate, fit_model
from gingercal.doe.terms import ORDERS, order_terms
from gingercal.errors import InputError
from gingercal.io.design_csv import read_csv_table

log = logging.getLogger(__name__)

FORMAT = "gingercal.rsm_fit"
FORMAT_VERSION = 1


@dataclass
class RsmFit:
    """Everything ``optimise fit`` computes.

    Attributes
    ----------
    names : factor names in the order of ``--factors``
    low, high : (k,) float64, actual levels coded −1 and +1
    coding_source : ``"design file"``, ``"min/max"`` or ``"given"`` per factor
    x_actual, x : (n, k) float64 actual and coded levels
    y : (n,) float64 response
    summary : the fit summary (see :func:`gingercal.doe.anova.fit_summary`)
    order : the model order fitted (``--model`` or the suggested one)
    full, reduced : the full model of that order and the backward-eliminated one
    removed : term names dropped by backward elimination, in order
    """

    path: Path
    names: tuple[str, ...]
    response: str
    units: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    coding_source: tuple[str, ...]
    run_ids: list[str]
    x_actual: np.ndarray
    x: np.ndarray
    y: np.ndarray
    summary: dict
    order: str
    full: ModelFit
    reduced: ModelFit
    removed: list[str]
    alpha: float
    notes: list[str] = field(default_factory=list)

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (self.low + self.high)

    @property
    def half(self) -> np.ndarray:
        return 0.5 * (self.high - self.low)

    def to_coded(self, x_actual: np.ndarray) -> np.ndarray:
        return (np.asarray(x_actual, float) - self.centre) / self.half

    def to_actual(self, x_coded: np.ndarray) -> np.ndarray:
        return self.centre + np.asarray(x_coded, float) * self.half

    def model(self, which: str) -> ModelFit:
        if which not in ("full", "reduced"):
            raise InputError(f"model {which!r}: expected 'full' or 'reduced'")
        return self.full if which == "full" else self.reduced


@dataclass(frozen=True)
class CodedTable:
    """A results CSV read for fitting: factor columns coded, the response, the coding used.

    ``x_actual``, ``x`` are (n, k) float64 actual and coded levels; ``y`` (n,) float64;
    ``low``/``high`` (k,) float64 the actual levels coded −1/+1; ``coding_source`` per
    factor ``"design file"``, ``"min/max"`` or ``"given"``.
    """

    path: Path
    names: tuple[str, ...]
    response: str
    units: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    coding_source: tuple[str, ...]
    run_ids: list[str]
    x_actual: np.ndarray
    x: np.ndarray
    y: np.ndarray


def read_coded(
    path: str | os.PathLike,
    factors: Sequence[str],
    response: str,
    levels: Mapping[str, tuple[float, float]] | None = None,
) -> CodedTable:
    """Read the factor and response columns of a results CSV and code the factors.

    Coding: x_coded = (x − (low + high)/2) / ((high − low)/2) with low/high
    from ``levels``, else the design file header, else the column's min/max.

    Raises
    ------
    InputError
        On a missing column, a missing or non-numeric value, a repeated or constant factor.
    """
    path = Path(path)
    names = tuple(n.strip() for n in factors)
    if not names or any(not n for n in names):
        raise InputError(f"--factors {','.join(factors)!r}: expected comma-separated factor column names")
    unique_names(names, "--factors")
    if response in names:
        raise InputError(f"--response {response!r} is also listed in --factors")
    t = read_csv_table(path)
    for n in (*names, response):
        t.column(n)  # raises, naming the file and the columns it has
    header_levels = t.factor_levels()
    x_actual = np.column_stack([t.numeric(n) for n in names])
    y = t.numeric(response)
    run_ids = t.column("run_id") if "run_id" in t.columns else [str(i + 1) for i in range(len(y))]
    low, high, src, units = [], [], [], []
    for j, n in enumerate(names):
        if levels and n in levels:
            lo, hi = levels[n]
            s, u = "given", header_levels.get(n, (0, 0, "1"))[2]
        elif n in header_levels:
            lo, hi, u = header_levels[n]
            s = "design file"
        else:
            lo, hi, u = float(x_actual[:, j].min()), float(x_actual[:, j].max()), "1"
            s = "min/max"
        if not hi > lo:
            raise InputError(f"{path}: column {n!r} is constant ({lo!r}); expected a factor that varies")
        low.append(float(lo)); high.append(float(hi)); src.append(s); units.append(u)
    low_a, high_a = np.array(low), np.array(high)
    x = (x_actual - 0.5 * (low_a + high_a)) / (0.5 * (high_a - low_a))
    return CodedTable(path, names, response, tuple(units), low_a, high_a, tuple(src), list(run_ids), x_actual, x, y)


def fit_results(
    path: str | os.PathLike,
    factors: Sequence[str],
    response: str,
    model: str = "auto",
    alpha: float = 0.1,
    levels: Mapping[str, tuple[float, float]] | None = None,
) -> RsmFit:
    """Fit response-surface models to a results CSV.

    Parameters
    ----------
    path
        A design CSV with its response filled in, or any CSV with one column per factor and the response.
    factors
        Factor column names (actual units); their order names interaction terms.
    response
        The response column.
    model
        ``auto`` (the fit summary's suggestion, at least linear) or one of
        ``linear``, ``2fi``, ``quadratic``, ``cubic``.
    alpha
        Backward-elimination threshold for the reduced model.
    levels
        Optional name -> (low, high) coding that overrides the design file's.

    Coding: as :func:`read_coded`.

    Raises
    ------
    InputError
        On a missing column, a missing or non-numeric value, a constant
        factor, too few runs or a singular design for the model.
    """
    if model != "auto" and model not in ORDERS[1:]:
        raise InputError(f"--model {model!r}: expected auto, {', '.join(ORDERS[1:])}")
    ct = read_coded(path, factors, response, levels)
    path, names, x, y, low_a, high_a = ct.path, ct.names, ct.x, ct.y, ct.low, ct.high
    summary = fit_summary(x, y)
    notes: list[str] = []
    order = model
    if model == "auto":
        order = summary["suggested"]
        if order == "mean":
            order = "linear"
            notes.append("no model order is significant at 0.05 (fit summary suggests 'mean'); fitted 'linear'")
    terms = order_terms(len(names), order)
    if len(y) <= len(terms):
        raise InputError(
            f"{path}: {len(y)} runs for a {order} model of {len(terms)} terms; expected more than {len(terms)} runs "
            "(a residual is needed for the ANOVA)"
        )
    c, h = 0.5 * (low_a + high_a), 0.5 * (high_a - low_a)
    full = fit_model(x, y, terms, names, c, h)
    reduced, removed = backward_eliminate(x, y, terms, names, c, h, alpha=alpha)
    lof = full.anova.get("lack_of_fit", {})
    if lof.get("p") is not None and lof["p"] < 0.05:
        notes.append(f"lack of fit of the {order} model is significant (p = {lof['p']:.4f})")
    return RsmFit(path, names, response, ct.units, low_a, high_a, ct.coding_source, ct.run_ids, ct.x_actual, x, y,
                  summary, order, full, reduced, removed, float(alpha), notes)


def model_json(fit: RsmFit, m: ModelFit) -> dict[str, Any]:
    """The JSON block of one model (``full_model`` / ``reduced_model``)."""
    d = m.diagnostics()
    coded = {r["term"]: r["coded"] for r in m.coefficients}
    actual = {r["term"]: r["actual"] for r in m.coefficients}
    return {
        "terms": m.term_names,
        "coded_coefficients": {t: coded[t] for t in m.term_names},
        "actual_coefficients": actual,
        "coefficients": m.coefficients,
        "anova": m.anova,
        "r2": m.stats["r2"], "adj_r2": m.stats["adj_r2"], "pred_r2": m.stats["pred_r2"],
        "adeq_precision": m.stats["adeq_precision"], "cv_percent": m.stats["cv_percent"],
        "press": m.stats["press"], "std_dev": m.stats["std_dev"], "mean": m.stats["mean"],
        "diagnostics": {"run_id": fit.run_ids, **{k: v.tolist() for k, v in d.items()}},
    }


def fit_json(fit: RsmFit, provenance: Mapping[str, Any]) -> dict[str, Any]:
    """The ``gingercal.rsm_fit`` document (see docs/formats.md)."""
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "provenance": dict(provenance),
        "response": fit.response,
        "factors": [
            {"name": n, "low": float(lo), "high": float(hi), "unit": u, "coding": s}
            for n, lo, hi, u, s in zip(fit.names, fit.low, fit.high, fit.units, fit.coding_source)
        ],
        "n_runs": int(len(fit.y)),
        "fit_summary": fit.summary,
        "model_order": fit.order,
        "suggested_order": fit.summary["suggested"],
        "alpha": fit.alpha,
        "removed_terms": fit.removed,
        "notes": fit.notes,
        "full_model": model_json(fit, fit.full),
        "reduced_model": model_json(fit, fit.reduced),
    }
