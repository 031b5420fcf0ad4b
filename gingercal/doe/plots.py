"""PNG plots of a response-surface fit: surfaces and contours per factor pair, predicted vs actual,
normal probability of residuals, and the solution set of a target solve."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from gingercal.doe.fit import RsmFit
from gingercal.io.atomic import atomic_write_bytes


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _figure().close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def _label(fit: RsmFit, j: int) -> str:
    u = fit.units[j]
    return fit.names[j] + ("" if u in ("", "1") else f" ({u})")


def surface_plots(fit: RsmFit, out_dir: Path, which: str = "full", hold: Mapping[str, float] | None = None,
                  target: float | None = None) -> list[Path]:
    """One PNG per factor pair: the fitted surface (3D) and its contours, other factors held at
    ``hold`` (actual units; default the centre), design points overlaid, the target contour drawn."""
    plt = _figure()
    m = fit.model(which)
    k = len(fit.names)
    base = np.zeros(k)
    for n, v in (hold or {}).items():
        j = fit.names.index(n)
        base[j] = (v - fit.centre[j]) / fit.half[j]
    paths = []
    pairs = list(itertools.combinations(range(k), 2)) if k > 1 else []
    for i, j in pairs:
        g = np.linspace(-1, 1, 61)
        A, B = np.meshgrid(g, g)
        pts = np.tile(base, (A.size, 1))
        pts[:, i], pts[:, j] = A.ravel(), B.ravel()
        Z = m.predict(pts).reshape(A.shape)
        Aa, Ba = fit.centre[i] + A * fit.half[i], fit.centre[j] + B * fit.half[j]
        fig = plt.figure(figsize=(12, 4.8), layout="constrained")
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        ax.plot_surface(Aa, Ba, Z, cmap="viridis", linewidth=0, antialiased=True, alpha=0.9)
        ax.set_xlabel(_label(fit, i)); ax.set_ylabel(_label(fit, j)); ax.set_zlabel(fit.response, labelpad=6)
        ax2 = fig.add_subplot(1, 2, 2)
        cs = ax2.contourf(Aa, Ba, Z, levels=14, cmap="viridis")
        ax2.contour(Aa, Ba, Z, levels=14, colors="k", linewidths=0.4)
        if target is not None and Z.min() < target < Z.max():
            ax2.contour(Aa, Ba, Z, levels=[target], colors="red", linewidths=2)
            ax2.plot([], [], color="red", label=f"{fit.response} = {target:g}")
            ax2.legend(loc="upper right", fontsize=8)
        fig.colorbar(cs, ax=ax2, label=fit.response)
        others = [n for n in range(k) if n not in (i, j)]
        on_slice = np.all(np.abs(fit.x[:, others] - base[others]) < 1e-9, axis=1) if others else np.ones(len(fit.y), bool)
        ax2.scatter(fit.x_actual[on_slice, i], fit.x_actual[on_slice, j], c="white", edgecolors="k", s=30,
                    label="design points", zorder=3)
        ax2.set_xlim(Aa.min(), Aa.max()); ax2.set_ylim(Ba.min(), Ba.max())
        ax2.set_xlabel(_label(fit, i)); ax2.set_ylabel(_label(fit, j))
        held = ", ".join(f"{fit.names[n]} = {fit.centre[n] + base[n] * fit.half[n]:.4g}" for n in others)
        fig.suptitle(f"{fit.response}: {which} {fit.order} model" + (f" ({held})" if held else ""))
        paths.append(_save(fig, out_dir / f"surface_{fit.names[i]}_{fit.names[j]}.png"))
    return paths


def diagnostic_plots(fit: RsmFit, out_dir: Path, which: str = "full") -> list[Path]:
    """Predicted vs actual, and the normal probability plot of externally studentised residuals."""
    from scipy import stats

    plt = _figure()
    m = fit.model(which)
    d = m.diagnostics()
    fig, ax = plt.subplots(figsize=(5.2, 5))
    lo, hi = min(d["actual"].min(), d["predicted"].min()), max(d["actual"].max(), d["predicted"].max())
    pad = 0.05 * (hi - lo or 1)
    ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], "k--", lw=1)
    ax.scatter(d["actual"], d["predicted"], c="tab:blue", edgecolors="k")
    ax.set_xlabel(f"actual {fit.response}"); ax.set_ylabel(f"predicted {fit.response}")
    r2 = m.stats["r2"]
    if fit.order == "gp":  # a GP interpolates its runs: the honest check is leave-one-out
        ax.set_ylabel(f"leave-one-out predicted {fit.response}")
        ax.set_title(f"LOO predicted vs actual (GP, Q² = {r2:.4f})")
    else:
        ax.set_title(f"Predicted vs actual ({which} {fit.order}, R² = {r2:.4f})")
    paths = [_save(fig, out_dir / "predicted_vs_actual.png")]
    r = d["studentised_external"]
    ok = np.isfinite(r)
    rs = np.sort(r[ok])
    n = len(rs)
    q = stats.norm.ppf((np.arange(1, n + 1) - 0.375) / (n + 0.25))  # Blom plotting positions
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4))
    axes[0].scatter(rs, q, c="tab:blue", edgecolors="k")
    if n > 1:
        axes[0].plot([q.min(), q.max()], [q.min(), q.max()], "k--", lw=1)
    axes[0].set_xlabel("externally studentised residual"); axes[0].set_ylabel("normal quantile")
    axes[0].set_title("Normal probability plot")
    axes[1].scatter(d["predicted"][ok], r[ok], c="tab:blue", edgecolors="k")
    axes[1].axhline(0, color="k", lw=1)
    for lim in (-3, 3):
        axes[1].axhline(lim, color="r", lw=1, ls=":")
    axes[1].set_xlabel(f"predicted {fit.response}"); axes[1].set_ylabel("externally studentised residual")
    axes[1].set_title("Residuals vs predicted")
    paths.append(_save(fig, out_dir / "residuals.png"))
    return paths


def solution_set_plot(fit: RsmFit, solved: Mapping[str, Any], out_dir: Path) -> Path | None:
    """The sampled iso-surface ŷ = T inside the bounds: every factor pair's projection (coloured by
    sensitivity), plus a 3D view for three factors; the recommended point starred."""
    ss = solved.get("solution_set")
    if not ss or ss["n"] == 0:
        return None
    plt = _figure()
    A = np.array(ss["actual"])
    s = np.array(ss["sensitivity"])
    rec = np.array([solved["solution"]["factors"][n] for n in fit.names])
    k = len(fit.names)
    pairs = list(itertools.combinations(range(k), 2)) if k > 1 else [(0, 0)]
    ncol = len(pairs) + (1 if k == 3 else 0)
    fig = plt.figure(figsize=(4.6 * ncol, 4.4), layout="constrained")
    sc = None
    for p, (i, j) in enumerate(pairs):
        ax = fig.add_subplot(1, ncol, p + 1)
        yj = A[:, j] if k > 1 else np.array(ss["predicted"])
        sc = ax.scatter(A[:, i], yj, c=s, cmap="plasma_r", s=6)
        ax.scatter([rec[i]], [rec[j] if k > 1 else solved["solution"]["predicted"]], marker="*", s=260,
                   c="lime", edgecolors="k", zorder=3, label="recommended")
        ax.set_xlabel(_label(fit, i)); ax.set_ylabel(_label(fit, j) if k > 1 else fit.response)
        if p == 0:
            ax.legend(loc="best", fontsize=8)
    if k == 3:
        ax = fig.add_subplot(1, ncol, ncol, projection="3d")
        ax.scatter(A[:, 0], A[:, 1], A[:, 2], c=s, cmap="plasma_r", s=4)
        ax.scatter([rec[0]], [rec[1]], [rec[2]], marker="*", s=260, c="lime", edgecolors="k")
        ax.set_xlabel(_label(fit, 0)); ax.set_ylabel(_label(fit, 1)); ax.set_zlabel(_label(fit, 2))
    if sc is not None:
        fig.colorbar(sc, ax=fig.axes, label=f"predicted change for ±{100 * solved['perturbation']:g} % of range",
                     shrink=0.85, pad=0.02)
    fig.suptitle(f"Solution set {fit.response} = {solved['goal']['target']:g} ({ss['n']} points)")
    return _save(fig, out_dir / "solution_set.png")
