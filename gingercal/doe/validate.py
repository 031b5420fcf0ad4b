"""``optimise validate``: simulate the solve's recommended point and points spread over its solution set, with
replicate seeds, on the batch runner, and compare each simulated mean with the model's 95 % prediction interval.

This is the lab's last step (method.md: "the optimal combination was simulated again and the simulated angle
compared with the measured one"), done for several points because the solution is a set, not a point.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
from scipy import stats

from gingercal.doe.batch import BatchReport, RunSpec, finished_result, run_batch
from gingercal.doe.scene_task import RUNS_DIR, SceneTask, _check_batch_key, prepare_task
from gingercal.errors import InputError
from gingercal.io.atomic import read_json, write_json
from gingercal.io.provenance import provenance
from gingercal.tolerances import CONFIDENCE_LEVEL

log = logging.getLogger(__name__)

FORMAT = "gingercal.optimise_validate"
FORMAT_VERSION = 1
FIT_FORMATS = ("gingercal.rsm_fit", "gingercal.gp_fit")

#: Validation run seeds are seed + 1000·replicate + SEED_OFFSET + point number: clear of the design's
#: seeds (seed + 1000·replicate + std order, std order < 500), so a validation run never repeats a design run.
SEED_OFFSET = 500

#: Plot file written into the output folder.
PLOT_FILE = "validation.png"


@dataclass(frozen=True)
class Point:
    """One point to validate: ``label`` (v01, v02, …), ``role`` (recommended / solution set / solution),
    factors in actual and coded units, the prediction and its standard errors (mean; new observation)."""

    label: str
    role: str
    factors: Mapping[str, float]
    coded: Mapping[str, float]
    predicted: float
    se_mean: float
    se_new: float


@dataclass
class Validation:
    """What ``optimise validate`` did: one row per point (see :func:`optimise_validate`), the batch report,
    the target (None for a min/max goal), the observable simulated, and where the JSON and PNG went."""

    points: list[dict]
    report: BatchReport
    target: float | None
    observable: str
    summary_path: Path
    plot_path: Path | None
    provenance: dict = field(default_factory=dict)
    target_reachable: bool = True

    def to_json(self) -> dict[str, Any]:
        r = self.report
        return {"format": FORMAT, "format_version": FORMAT_VERSION, "target": self.target,
                "observable": self.observable, "target_reachable": self.target_reachable,
                "confidence_level": CONFIDENCE_LEVEL, "points": self.points,
                "all_inside_prediction_interval": all(p["inside_pi"] for p in self.points if p["inside_pi"] is not None),
                "finished": r.finished, "skipped": r.skipped, "retried": r.retried, "failed": r.failed,
                "wall_s": r.wall_s, "plot": str(self.plot_path) if self.plot_path else None,
                "provenance": self.provenance}


def read_fit_document(path: str | os.PathLike, nearest: bool = False) -> dict[str, Any]:
    """Read an ``optimise fit --json`` document that holds a solve (``nearest``: also one whose target was out
    of reach, whose solution is then the nearest point).

    Raises
    ------
    FileFormatError
        Not JSON or not a fit document.
    InputError
        No solve in it (fit was run without --target/--minimise/--maximise) or the target was out of reach.
    """
    from gingercal.errors import FileFormatError

    path = Path(path)
    doc = read_json(path)
    if doc.get("format") not in FIT_FORMATS:
        raise FileFormatError(f"{path}: format {doc.get('format')!r}; expected the --json of 'gingercal optimise fit' "
                              f"({' or '.join(FIT_FORMATS)})")
    if "solution" not in doc or "solve" not in doc:
        raise InputError(f"{path}: holds no solve; run 'gingercal optimise fit' with --target T (or --minimise/"
                         "--maximise) and --json")
    if "prediction_se" not in doc["solution"] or doc["solve"].get("noise_var") is None:
        raise InputError(f"{path}: the solve has no prediction standard errors or residual variance (an older "
                         "gingercal, or a model without residual degrees of freedom); refit with this version")
    if doc.get("feasible") is False and not nearest:
        raise InputError(f"{path}: the fit's target was not reachable ({doc['solve'].get('message', '')}); "
                         "nothing to validate")
    return doc


def _point(label: str, role: str, names, factors, coded, predicted, se_mean, se_new) -> Point:
    return Point(label, role, {n: float(factors[n]) for n in names}, {n: float(coded[n]) for n in names},
                 float(predicted), float(se_mean), float(se_new))


def pick_points(doc: Mapping[str, Any], points: int) -> list[Point]:
    """The recommended point, then ``points − 1`` more spread over the solution set.

    Spread: greedy farthest-point sampling in coded units — each next point is the point of the
    sampled solution set farthest from all points already chosen (the recommended one first), so a
    curve or surface of solutions is covered end to end. For a min/max goal (no solution set) the
    next points are the search's other distinct optima.
    """
    if points < 1:
        raise InputError(f"--points {points}: expected ≥ 1 (the recommended point)")
    names = [f["name"] for f in doc["factors"]]
    sol = doc["solution"]
    out = [_point("v01", "recommended", names, sol["factors"], sol["coded"], sol["predicted"],
                  sol["prediction_se"], sol["prediction_se_new"])]
    ss = doc.get("solution_set")
    if ss and ss.get("n", 0) > 0:
        C = np.asarray(ss["coded"], dtype=np.float64)
        A = np.asarray(ss["actual"], dtype=np.float64)
        chosen = [np.array([sol["coded"][n] for n in names])]
        dmin = np.linalg.norm(C - chosen[0], axis=1)
        while len(out) < points and dmin.max() > 1e-9:
            i = int(np.argmax(dmin))
            out.append(_point(f"v{len(out) + 1:02d}", "solution set", names, dict(zip(names, A[i])),
                              dict(zip(names, C[i])), ss["predicted"][i], ss["prediction_se"][i],
                              ss["prediction_se_new"][i]))
            dmin = np.minimum(dmin, np.linalg.norm(C - C[i], axis=1))
    else:
        for s in doc.get("solutions", [])[1:]:
            if len(out) >= points:
                break
            out.append(_point(f"v{len(out) + 1:02d}", "solution", names, s["factors"], s["coded"], s["predicted"],
                              s["prediction_se"], s["prediction_se_new"]))
    if len(out) < points:
        log.info("validate: %d point(s) asked, %d distinct available", points, len(out))
    return out


def interval_quantile(df: float | None) -> float:
    """The two-sided 95 % quantile: Student t on ``df`` residual degrees of freedom, normal when None (a GP)."""
    q = 0.5 + CONFIDENCE_LEVEL / 2
    return float(stats.norm.ppf(q) if df is None or not math.isfinite(df) else stats.t.ppf(q, df))


def prediction_interval(predicted: float, se_mean: float, noise_var: float, n_obs: float,
                        df: float | None) -> list[float]:
    """95 % prediction interval of the mean of ``n_obs`` new observations (Design-Expert's confirmation interval):
    ŷ ± q · √(se_mean² + σ² / n_obs), σ² the model's residual variance, q :func:`interval_quantile`."""
    half = interval_quantile(df) * math.sqrt(se_mean**2 + noise_var / n_obs)
    return [predicted - half, predicted + half]


def optimise_validate(fit_json: str | os.PathLike, out: str | os.PathLike, materials: str | os.PathLike,
                      scene: str | None = "repose", clump: str | os.PathLike | None = None,
                      population: str | os.PathLike | None = None, mapping: Mapping[str, str] | None = None,
                      replicates: int = 3, points: int = 3, seed: int = 0, flank: str = "pooled",
                      scene_file: str | os.PathLike | None = None, options: Mapping[str, Any] | None = None,
                      workers: int | None = None, scheduler: str | None = None, cluster: str | None = None,
                      retries: int = 2, design_replicates: int = 1,
                      progress: Callable[[str, str, int, int], None] | None = None, task: SceneTask | None = None,
                      plot: bool = True, nearest: bool = False, measure: str = "image") -> Validation:
    """The ``gingercal optimise validate`` step: simulate the solve's points and compare with the prediction.

    Parameters
    ----------
    fit_json : path
        The ``--json`` of ``gingercal optimise fit`` with a solve (``--method rsm`` or ``gp``).
    out : path
        Output folder: ``runs/v01[_repK]/`` per run (as ``optimise run``), ``optimise_validate.json``, ``validation.png``.
    materials, scene, clump, population, mapping, flank, scene_file, options
        As :func:`gingercal.doe.scene_task.optimise_run` (the inputs the design's runs used).
    replicates : int
        Runs per point, each with its own seed (seed + 1000·replicate + 500 + point number).
    points : int
        The recommended point plus ``points − 1`` spread over the solution set (:func:`pick_points`).
    design_replicates : int
        Simulations averaged into each design response (``optimise run --replicates``): the fit's residual
        variance is that of such a mean, so ``replicates`` runs count as ``replicates / design_replicates``
        observations in the prediction interval.
    workers, scheduler, cluster, retries
        As :func:`~gingercal.doe.batch.run_batch`; a rerun skips finished runs.
    measure : str
        Repose: ``image`` or ``positions``, as :func:`~gingercal.doe.scene_task.optimise_run` (give the design's).
    nearest : bool
        Accept a fit whose target was out of reach and validate its nearest point (``target_reachable``
        is then False in the result); by default such a fit is refused.

    Returns
    -------
    Validation
        Per point: ``label``, ``role``, ``factors``, ``coded``, ``predicted``, ``prediction_interval`` (95 %, of the
        mean of the point's replicates), ``simulated_mean``, ``simulated_sd``, ``n``, ``simulated_ci95`` (t on n − 1),
        ``values``, ``error_vs_target_percent`` (100 (mean − T) / T; None for a min/max goal),
        ``error_vs_predicted_percent``, ``inside_pi``, ``missing`` (why replicates are absent).
        ``report.failed`` lists runs that failed after their retries (the CLI exits with BatchError's code).
    """
    if replicates < 1:
        raise InputError(f"--replicates {replicates}: expected ≥ 1")
    if design_replicates < 1:
        raise InputError(f"--design-replicates {design_replicates}: expected ≥ 1")
    fit_json = Path(fit_json)
    doc = read_fit_document(fit_json, nearest)
    names = [f["name"] for f in doc["factors"]]
    pts = pick_points(doc, points)
    built, scene, observable, targets = prepare_task(names, materials, scene, clump, population, mapping, flank,
                                                     scene_file, options, fit_json, measure)
    task = built if task is None else task
    specs = [RunSpec(p.label, dict(p.factors), seed=seed + 1000 * rep + SEED_OFFSET + i + 1, replicate=rep)
             for rep in range(1, replicates + 1) for i, p in enumerate(pts)]
    for s in specs[: len(pts)]:
        task.materials_for(s)  # every point's values are valid material values before anything runs
    out = Path(out)
    root = out / RUNS_DIR
    _check_batch_key(root, task)
    report = run_batch(task, specs, root, retries=retries, scheduler=scheduler, cluster=cluster, workers=workers,
                       progress=progress)
    solve = doc["solve"]
    goal = solve.get("goal", {})
    target = goal.get("target") if goal.get("kind") == "target" else None
    noise_var = float(solve["noise_var"])
    df = solve.get("interval_df")
    rows = []
    for i, p in enumerate(pts):
        vals, missing = [], []
        for s in specs:
            if s.run_id != p.label:
                continue
            d = finished_result(root / s.folder_name, s)
            v = d["result"].get("observables", {}).get(observable) if d is not None else None
            if d is None:
                missing.append(f"{s.folder_name}: {report.failed.get(s.folder_name, 'not finished')}")
            elif v is None:
                missing.append(f"{s.folder_name}: no {observable} ({'; '.join(d['result'].get('flags', {})) or 'NaN'})")
            else:
                vals.append(float(v))
        n = len(vals)
        mean = float(np.mean(vals)) if n else None
        sd = float(np.std(vals, ddof=1)) if n > 1 else None
        ci = None
        if n > 1:
            h = float(stats.t.ppf(0.5 + CONFIDENCE_LEVEL / 2, n - 1)) * sd / math.sqrt(n)
            ci = [mean - h, mean + h]
        pi = prediction_interval(p.predicted, p.se_mean, noise_var, max(n, 1) / design_replicates, df)
        rows.append({
            "label": p.label, "role": p.role, "factors": dict(p.factors), "coded": dict(p.coded),
            "predicted": p.predicted, "prediction_interval": pi, "n_observations": max(n, 1) / design_replicates,
            "simulated_mean": mean, "simulated_sd": sd, "n": n, "simulated_ci95": ci, "values": vals,
            "error_vs_target_percent": (100.0 * (mean - target) / target
                                        if mean is not None and target not in (None, 0) else None),
            "error_vs_predicted_percent": (100.0 * (mean - p.predicted) / p.predicted
                                           if mean is not None and p.predicted != 0 else None),
            "inside_pi": (bool(pi[0] <= mean <= pi[1]) if mean is not None else None),
            "missing": missing,
        })
    prov = provenance("optimise validate", {"fit": fit_json, "materials": materials,
                                            **({"clump": clump} if clump else {"population": population}),
                                            **({"scene_file": scene_file} if scene_file else {})},
                      {"scene": scene, "observable": observable, "flank": flank, "replicates": replicates,
                       "points": points, "seed": seed, "design_replicates": design_replicates,
                       "map": {f: f"{s}.{p}" for f, (s, p) in targets.items()}, "options": dict(options or {}),
                       "method": doc.get("method", "rsm"), "runs_folder": str(root)})
    res = Validation(rows, report, target, observable, out / "optimise_validate.json", None, prov,
                     target_reachable=doc.get("feasible") is not False)
    if plot and any(r["simulated_mean"] is not None for r in rows):
        res.plot_path = validation_plot(rows, target, doc.get("response", observable), out / PLOT_FILE)
    write_json(res.summary_path, res.to_json())
    return res


def validation_plot(rows: list[dict], target: float | None, response: str, path: Path) -> Path:
    """Predicted (95 % PI bars) beside simulated mean (95 % CI bars, replicates as dots) for each point; target line."""
    from gingercal.doe.plots import _figure, _save

    plt = _figure()
    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(rows) + 2.5), 4.6))
    x = np.arange(len(rows), dtype=float)
    for i, r in enumerate(rows):
        lo, hi = r["prediction_interval"]
        ax.errorbar(x[i] - 0.12, r["predicted"], yerr=[[r["predicted"] - lo], [hi - r["predicted"]]], fmt="s",
                    color="tab:blue", capsize=4, label="predicted, 95 % PI" if i == 0 else None)
        if r["simulated_mean"] is not None:
            m = r["simulated_mean"]
            yerr = [[m - r["simulated_ci95"][0]], [r["simulated_ci95"][1] - m]] if r["simulated_ci95"] else None
            ax.errorbar(x[i] + 0.12, m, yerr=yerr, fmt="o", color="tab:orange", capsize=4,
                        label="simulated mean, 95 % CI" if i == 0 else None)
            ax.scatter(np.full(len(r["values"]), x[i] + 0.28), r["values"], s=10, color="tab:orange", alpha=0.6)
    if target is not None:
        ax.axhline(target, color="tab:red", lw=1, ls="--", label=f"target {target:g}")
    ax.set_xticks(x, [f"{r['label']}\n{'recommended' if r['role'] == 'recommended' else r['role']}" for r in rows])
    ax.set_ylabel(response)
    ax.set_title("Validation at the solution: predicted vs simulated")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)
