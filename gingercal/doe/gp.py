"""``--method gp``: a Gaussian-process surrogate of a response (scikit-learn's GaussianProcessRegressor, an
anisotropic Matérn 5/2 or RBF kernel plus a white-noise term), with the same interface the solve uses."""

from __future__ import annotations

import logging
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from gingercal.doe.fit import CodedTable, read_coded
from gingercal.errors import InputError

log = logging.getLogger(__name__)

FORMAT = "gingercal.gp_fit"
FORMAT_VERSION = 1

#: Kernels ``--gp-kernel`` accepts: a stationary Matérn 5/2 or RBF (constant prior mean), or a quadratic
#: trend (the RSM's polynomial as a Bayesian regression, kernel C_q (x·x' + 1)²) plus a Matérn 5/2 residual.
KERNELS = ("matern52", "rbf", "quadratic+matern52")

#: Bounds of the length scales in coded units (the box is 2 wide): below 0.05 the GP would interpolate
#: noise between neighbouring runs, above 100 a factor is flat.
LENGTH_SCALE_BOUNDS = (0.05, 100.0)

#: Bounds of the white-noise variance, as a fraction of the response variance (normalize_y).
NOISE_BOUNDS = (1e-8, 1.0)


def _sklearn():
    try:
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Matern, WhiteKernel
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise InputError("--method gp needs scikit-learn; install it with: pip install 'gingercal[gp]'") from exc
    return GaussianProcessRegressor, RBF, ConstantKernel, Matern, WhiteKernel


@dataclass
class GpModel:
    """A fitted GP in coded units, answering what :func:`gingercal.doe.solve.solve` asks of a model.

    ``noise_var`` is the fitted white-noise variance (response units²): the scatter of one
    new observation about the GP mean. Intervals use the normal quantile (``df_resid`` is ∞).
    """

    gpr: Any
    names: tuple[str, ...]
    noise_var: float
    df_resid: float = math.inf
    stats: dict[str, Any] = field(default_factory=dict)
    loo: dict[str, np.ndarray] = field(default_factory=dict)
    kernel_kind: str = "matern52"
    #: normalize_y's shift and scale of the response (its mean and population SD, as scikit-learn computes them)
    y_mean: float = 0.0
    y_std: float = 1.0

    def _parts(self):
        """(X_train, α, y mean, y std, c, ℓ, c_q): the fitted posterior mean's pieces (see :meth:`mean_and_gradient`)."""
        g = self.gpr
        kern = g.kernel_
        stat = kern.k1.k1 if self.kernel_kind == "quadratic+matern52" else kern.k1
        cq = float(kern.k1.k2.k1.constant_value) if self.kernel_kind == "quadratic+matern52" else 0.0
        ls = np.broadcast_to(np.asarray(stat.k2.length_scale, dtype=np.float64), (g.X_train_.shape[1],))
        return (g.X_train_, np.ravel(g.alpha_), self.y_mean, self.y_std, float(stat.k1.constant_value), ls, cq)

    def mean_and_gradient(self, x: np.ndarray, gradient: bool = True):
        """(m,) GP mean and (m, k) its gradient at (m, k) coded points, in closed form.

        mean(x) = s · Σ_i k(x, X_i) α_i + ȳ with α = K⁻¹ (y − ȳ)/s (scikit-learn's ``alpha_``; the white
        noise does not enter k(x, X_i) for x off the training points). With d = (x − X_i)/ℓ, r = |d|:
        Matérn 5/2 k = c (1 + √5 r + 5r²/3) e^{−√5 r}, ∂k/∂x = −(5c/3)(1 + √5 r) e^{−√5 r} d/ℓ;
        RBF k = c e^{−r²/2}, ∂k/∂x = −k d/ℓ; quadratic trend k = c_q (x·X_i + 1)², ∂k/∂x = 2 c_q (x·X_i + 1) X_i.
        """
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        X, alpha, ym, ys, c, ls, cq = self._parts()
        d = (x[:, None, :] - X[None, :, :]) / ls
        r = np.sqrt((d * d).sum(axis=2))
        if self.kernel_kind == "rbf":
            K = c * np.exp(-0.5 * r * r)
            dK = -K[:, :, None] * d / ls
        else:
            e = np.exp(-math.sqrt(5.0) * r)
            K = c * (1.0 + math.sqrt(5.0) * r + 5.0 / 3.0 * r * r) * e
            dK = (-(5.0 * c / 3.0) * (1.0 + math.sqrt(5.0) * r) * e)[:, :, None] * d / ls
        if cq:
            dot = x @ X.T + 1.0
            K = K + cq * dot * dot
            dK = dK + (2.0 * cq * dot)[:, :, None] * X[None, :, :]
        mean = ys * (K @ alpha) + ym
        if not gradient:
            return mean, None
        return mean, ys * np.einsum("mnk,n->mk", dK, alpha)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """(m,) GP mean at (m, k) coded points."""
        return self.mean_and_gradient(x, gradient=False)[0]

    def prediction_se(self, x: np.ndarray, new_observation: bool = False) -> np.ndarray:
        """(m,) predictive SD of the GP mean (or, ``new_observation``, of one new observation) at (m, k) coded points."""
        _, sd = self.gpr.predict(np.atleast_2d(np.asarray(x, dtype=np.float64)), return_std=True)
        # scikit-learn's std includes the WhiteKernel term (its diagonal is part of kernel_.diag)
        var = np.asarray(sd, dtype=np.float64) ** 2
        if not new_observation:
            var = np.clip(var - self.noise_var, 0.0, None)
        return np.sqrt(var)

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """(m, k) gradient of the GP mean in coded units (closed form, :meth:`mean_and_gradient`)."""
        return self.mean_and_gradient(x)[1]

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Leave-one-out diagnostics (hyperparameters fixed): actual, LOO predicted, residual, standardised residual."""
        return dict(self.loo)


@dataclass
class GpFit:
    """What ``optimise fit --method gp`` computes; the attributes the solve and the plots read match
    :class:`gingercal.doe.fit.RsmFit`'s."""

    table: CodedTable
    model_: GpModel
    kernel: str
    seed: int
    order: str = "gp"
    notes: list[str] = field(default_factory=list)

    # the RsmFit attributes the solve and the plots use
    @property
    def path(self) -> Path:
        return self.table.path

    @property
    def names(self) -> tuple[str, ...]:
        return self.table.names

    @property
    def response(self) -> str:
        return self.table.response

    @property
    def units(self) -> tuple[str, ...]:
        return self.table.units

    @property
    def low(self) -> np.ndarray:
        return self.table.low

    @property
    def high(self) -> np.ndarray:
        return self.table.high

    @property
    def coding_source(self) -> tuple[str, ...]:
        return self.table.coding_source

    @property
    def run_ids(self) -> list[str]:
        return self.table.run_ids

    @property
    def x(self) -> np.ndarray:
        return self.table.x

    @property
    def x_actual(self) -> np.ndarray:
        return self.table.x_actual

    @property
    def y(self) -> np.ndarray:
        return self.table.y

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

    def model(self, which: str = "full") -> GpModel:
        if which != "full":
            raise InputError(f"--solve-model {which!r}: a GP has one model; use full (the default)")
        return self.model_


def make_kernel(k: int, kernel: str = "matern52"):
    """The kernel before fitting: C · Matérn(ν = 5/2) (or RBF) with one length scale per factor, + white noise."""
    from sklearn.gaussian_process.kernels import DotProduct

    _, RBF, ConstantKernel, Matern, WhiteKernel = _sklearn()
    if kernel not in KERNELS:
        raise InputError(f"--gp-kernel {kernel!r}: expected one of {', '.join(KERNELS)}")
    ls = np.ones(k)
    core = (RBF(length_scale=ls, length_scale_bounds=LENGTH_SCALE_BOUNDS) if kernel == "rbf"
            else Matern(length_scale=ls, length_scale_bounds=LENGTH_SCALE_BOUNDS, nu=2.5))
    stationary = ConstantKernel(1.0, (1e-3, 1e3)) * core
    if kernel == "quadratic+matern52":
        # (x·x' + 1)² spans 1, x_i, x_i x_j, x_i²: the quadratic model's terms, coefficients with a Gaussian prior
        stationary = stationary + ConstantKernel(1.0, (1e-3, 1e3)) * DotProduct(1.0, "fixed") ** 2
    return stationary + WhiteKernel(noise_level=1e-2, noise_level_bounds=NOISE_BOUNDS)


def fit_gp_arrays(x: np.ndarray, y: np.ndarray, names: Sequence[str], kernel: str = "matern52", seed: int = 0,
                  restarts: int = 8) -> tuple[GpModel, list[str]]:
    """Fit the GP to (n, k) coded ``x`` and (n,) ``y``; hyperparameters by maximum marginal likelihood
    (L-BFGS-B from the initial kernel and ``restarts`` seeded random starts).

    Returns the model and notes (e.g. an optimiser warning).
    """
    GaussianProcessRegressor, *_ = _sklearn()
    if kernel not in KERNELS:
        raise InputError(f"--gp-kernel {kernel!r}: expected one of {', '.join(KERNELS)}")
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n, k = x.shape
    if n < k + 2:
        raise InputError(f"--method gp: {n} runs for {k} factors; expected at least {k + 2} runs")
    if not np.ptp(y) > 0:
        raise InputError("--method gp: the response is constant; nothing to model")
    gpr = GaussianProcessRegressor(kernel=make_kernel(k, kernel), normalize_y=True, n_restarts_optimizer=restarts,
                                   random_state=seed)
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gpr.fit(x, y)
    for w in caught:
        msg = " ".join(str(w.message).split())
        if msg and msg not in notes:
            notes.append(f"GP hyperparameter fit: {msg[:200]}")
    # normalize_y: the GP models (y − mean)/SD, so the kernel lives in units of the response variance
    y_mean, y_std = float(y.mean()), float(y.std())
    scale = y_std**2
    kern = gpr.kernel_
    noise_var = float(kern.k2.noise_level) * scale
    stat = kern.k1.k1 if kernel == "quadratic+matern52" else kern.k1  # C · Matérn (or RBF)
    signal_var = float(stat.k1.constant_value) * scale
    lengths = np.atleast_1d(stat.k2.length_scale).astype(float)
    trend_var = float(kern.k1.k2.k1.constant_value) * scale if kernel == "quadratic+matern52" else None
    # closed-form leave-one-out with the fitted hyperparameters (Rasmussen & Williams 2006, eq. 5.12)
    K = kern(x)
    yn = (y - y_mean) / y_std
    Kinv = np.linalg.inv(K)
    a = Kinv @ yn
    d = np.diag(Kinv)
    loo_mean = (yn - a / d) * y_std + y_mean
    loo_sd = np.sqrt(1.0 / d) * y_std
    resid = y - loo_mean
    sst = float(((y - y.mean()) ** 2).sum())
    press = float((resid**2).sum())
    at_bound = [nm for nm, L in zip(names, lengths) if L >= 0.999 * LENGTH_SCALE_BOUNDS[1]]
    if at_bound:
        what = "the residual about the quadratic trend" if kernel == "quadratic+matern52" else "the response"
        notes.append(f"length scale of {', '.join(at_bound)} at its upper bound: {what} is flat in that factor")
    model = GpModel(gpr, tuple(names), noise_var, kernel_kind=kernel, y_mean=y_mean, y_std=y_std)
    model.stats = {
        "kernel": str(kern), "kernel_kind": kernel,
        "length_scales_coded": {nm: float(L) for nm, L in zip(names, lengths)},
        "signal_sd": math.sqrt(signal_var), "noise_sd": math.sqrt(noise_var),
        "trend_sd": math.sqrt(trend_var) if trend_var is not None else None,
        "log_marginal_likelihood": float(gpr.log_marginal_likelihood_value_),
        "loo_rmse": math.sqrt(press / n), "loo_q2": 1.0 - press / sst if sst > 0 else None, "press": press,
        "mean": float(y.mean()), "n": n, "restarts": restarts, "seed": seed,
        "r2": 1.0 - press / sst if sst > 0 else None,  # what the predicted-vs-actual plot prints: Q² (LOO)
    }
    model.loo = {"actual": y, "predicted": loo_mean, "residual": resid, "loo_sd": loo_sd,
                 "studentised_external": resid / loo_sd}
    return model, notes


def fit_gp(path: str | os.PathLike, factors: Sequence[str], response: str,
           levels: Mapping[str, tuple[float, float]] | None = None, kernel: str = "matern52", seed: int = 0,
           restarts: int = 8) -> GpFit:
    """Fit a GP surrogate to a results CSV (coding as :func:`gingercal.doe.fit.read_coded`).

    Raises
    ------
    InputError
        As :func:`~gingercal.doe.fit.read_coded`; too few runs; a constant response; scikit-learn missing.
    """
    ct = read_coded(path, factors, response, levels)
    model, notes = fit_gp_arrays(ct.x, ct.y, ct.names, kernel=kernel, seed=seed, restarts=restarts)
    return GpFit(ct, model, kernel, seed, notes=notes)


def gp_json(fit: GpFit, provenance: Mapping[str, Any]) -> dict[str, Any]:
    """The ``gingercal.gp_fit`` document (see docs/optimise.md)."""
    m = fit.model_
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "provenance": dict(provenance),
        "method": "gp",
        "response": fit.response,
        "factors": [
            {"name": n, "low": float(lo), "high": float(hi), "unit": u, "coding": s}
            for n, lo, hi, u, s in zip(fit.names, fit.low, fit.high, fit.units, fit.coding_source)
        ],
        "n_runs": int(len(fit.y)),
        "model_order": "gp",
        "gp": {k: v for k, v in m.stats.items() if k != "r2"},
        "notes": fit.notes,
        "loo": {"run_id": fit.run_ids, **{k: v.tolist() for k, v in m.loo.items()}},
    }
