"""The ``optimise design`` and ``optimise fit`` steps as library calls: options -> files and results."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from gingercal.doe import designs as D
from gingercal.doe.factors import Factor, read_design_toml
from gingercal.doe.fit import fit_json, fit_results
from gingercal.errors import InputError
from gingercal.io.atomic import write_json
from gingercal.io.design_csv import read_csv_table, write_design_csv
from gingercal.io.provenance import provenance

log = logging.getLogger(__name__)


@dataclass
class DesignResult:
    """What ``optimise design`` made: the design, where it was written, and (from a path) the step chosen."""

    design: D.Design
    out: Path
    responses: list[str]
    path_choice: D.PathChoice | None = None
    provenance: dict[str, Any] = field(default_factory=dict)


def optimise_design(
    kind: str | None,
    out: str | os.PathLike,
    factors: Sequence[Factor] = (),
    config: str | os.PathLike | None = None,
    responses: Sequence[str] | None = None,
    seed: int | None = None,
    centre_points: int | None = None,
    alpha: str | float | None = None,
    runs: int | None = None,
    steps: int | None = None,
    start: Mapping[str, float] | None = None,
    step: Mapping[str, float] | None = None,
    randomise: bool | None = None,
    from_path: str | os.PathLike | None = None,
    path_response: str | None = None,
    target: float | None = None,
    force: bool = False,
) -> DesignResult:
    """Build a design from options (or a TOML file, options winning) and write its design CSV to ``out``.

    ``from_path`` + ``path_response`` + ``target``: read a steepest-ascent path's
    results CSV, take the step with the smallest |y − T|/|T| as the centre and
    its neighbours as the low/high levels (method.md's procedure).

    Raises
    ------
    InputError
        On conflicting or missing options; the output exists and not ``force``.
    """
    out = Path(out)
    if out.exists() and not force:
        raise InputError(f"{out}: already exists; pass --force to overwrite it")
    settings: dict[str, Any] = {}
    factors = list(factors)
    paths: dict[str, tuple[float, float, str]] = {}
    inputs: dict[str, Path] = {}
    if config is not None:
        cfg = read_design_toml(config)
        settings = dict(cfg.settings)
        inputs["config"] = Path(config)
        if not factors:
            factors = list(cfg.factors)
        paths = dict(cfg.paths)
    kind = kind or settings.get("kind")
    if kind is None:
        raise InputError("design kind missing: give it as an argument or as 'kind' in [design] of the TOML file")
    if kind not in D.KINDS:
        raise InputError(f"design kind {kind!r}: expected one of {', '.join(D.KINDS)}")

    def opt(value, key, default=None):
        return value if value is not None else settings.get(key, default)

    seed = opt(seed, "seed", 0)
    responses = list(opt(responses, "responses", ["y"]))
    choice = None
    if from_path is not None:
        if factors or paths:
            raise InputError("--from-path sets the factors from the path; do not also give --factor or [factors]")
        if path_response is None or target is None:
            raise InputError("--from-path needs --path-response (the path's response column) and --target")
        t = read_csv_table(from_path)
        inputs["path"] = Path(from_path)
        levels = t.factor_levels()
        if not levels:
            raise InputError(f"{from_path}: no design header; expected a steepest-ascent design CSV with responses")
        names = list(levels)
        std = t.numeric("std_order")
        idx = np.argsort(std)
        lv = np.column_stack([t.numeric(n) for n in names])[idx]
        yv = t.numeric(path_response)[idx]
        choice = D.factors_around_step(names, lv, yv, float(target), [levels[n][2] for n in names])
        factors = list(choice.factors)
    default_random = kind != "steepest-ascent"
    randomise = bool(opt(randomise, "randomise", default_random))
    if kind == "steepest-ascent":
        nsteps = opt(steps, "steps")
        if nsteps is None:
            raise InputError("steepest-ascent design: give --steps N (the number of points on the path)")
        if start or step or paths:
            st = dict(start or {n: v[0] for n, v in paths.items()})
            sp = dict(step or {n: v[1] for n, v in paths.items()})
            units = {n: v[2] for n, v in paths.items()}
            if factors:
                raise InputError("steepest-ascent design: give either --factor LOW:HIGH ranges or --start/--step, not both")
            design = D.steepest_ascent_from_step(st, sp, int(nsteps), units, seed=seed, randomise=randomise)
        else:
            design = D.steepest_ascent(factors, int(nsteps), seed=seed, randomise=randomise)
    else:
        if paths:
            raise InputError(f"{kind} design: factors need low/high levels, not start/step")
        if not factors:
            raise InputError(f"{kind} design: no factors; give --factor NAME=LOW:HIGH (or a TOML file)")
        kw: dict[str, Any] = {"seed": seed, "randomise": randomise}
        cp = opt(centre_points, "centre_points")
        if kind in ("box-behnken", "central-composite", "factorial-2") and cp is not None:
            kw["centre_points"] = int(cp)
        if kind == "central-composite":
            kw["alpha"] = opt(alpha, "alpha", "rotatable")
        if kind in ("plackett-burman", "latin-hypercube"):
            r = opt(runs, "runs")
            if kind == "latin-hypercube" and r is None:
                raise InputError("latin-hypercube design: give --runs N")
            if r is not None:
                kw["runs"] = int(r)
        design = D.make_design(kind, factors, **kw)
    if choice is not None:
        design.parameters.update(path=str(from_path), path_response=path_response, target=target,
                                 path_step=choice.step, path_errors_percent=list(choice.errors_percent))
    params = {
        "kind": kind, "factors": [f.__dict__ for f in design.factors], "responses": responses,
        **design.parameters,
    }
    prov = provenance("optimise design", inputs=inputs, parameters=params)
    write_design_csv(out, design, responses, prov)
    return DesignResult(design, out, responses, choice, prov)


def _parse_goal(target, minimise, maximise):
    from gingercal.doe.solve import Goal

    n = sum([target is not None, bool(minimise), bool(maximise)])
    if n > 1:
        raise InputError("give at most one of --target, --minimise, --maximise")
    if target is not None:
        return Goal("target", float(target))
    if minimise:
        return Goal("minimise")
    if maximise:
        return Goal("maximise")
    return None


def optimise_fit(
    results: str | os.PathLike,
    factors: Sequence[str],
    response: str,
    model: str = "auto",
    alpha: float = 0.1,
    levels: Mapping[str, tuple[float, float]] | None = None,
    target: float | None = None,
    minimise: bool = False,
    maximise: bool = False,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    solve_model: str = "full",
    starts: int = 64,
    seed: int = 0,
    json_path: str | os.PathLike | None = None,
    plots_dir: str | os.PathLike | None = None,
    method: str = "rsm",
    gp_kernel: str = "matern52",
) -> dict[str, Any]:
    """Fit, analyse and (with a goal) solve; optionally write the JSON and the PNG plots.

    ``method``: ``rsm`` (polynomial response surface with ANOVA, the default) or ``gp``
    (Gaussian-process surrogate, :mod:`gingercal.doe.gp`; ``model``, ``alpha`` and a
    ``reduced`` solve model do not apply to it).

    Returns ``{"fit": RsmFit | GpFit, "document": the gingercal.rsm_fit (or gingercal.gp_fit) dict,
    "solve": dict | None, "plots": [paths]}``.  A target the model cannot reach inside the
    bounds is not an error here: ``solve["feasible"]`` is False, with ``solve["message"]``
    naming the reachable range (the CLI exits with ConvergenceError's code after writing the outputs).
    """
    if method not in ("rsm", "gp"):
        raise InputError(f"--method {method!r}: expected rsm or gp")
    if method == "gp":
        if model != "auto":
            raise InputError(f"--model {model}: applies to --method rsm; a GP has no polynomial order")
        if solve_model != "full":
            raise InputError(f"--solve-model {solve_model}: applies to --method rsm; a GP has one model")
        from gingercal.doe.gp import fit_gp, gp_json

        fit = fit_gp(results, factors, response, levels=levels, kernel=gp_kernel, seed=seed)
    else:
        fit = fit_results(results, factors, response, model=model, alpha=alpha, levels=levels)
    goal = _parse_goal(target, minimise, maximise)
    solved = None
    if goal is not None:
        from gingercal.doe.solve import solve

        solved = solve(fit, goal, which=solve_model, bounds=bounds, starts=starts, seed=seed)
    params = {"factors": list(factors), "response": response, "method": method, "model": model, "alpha": alpha,
              "levels": {k: list(v) for k, v in (levels or {}).items()}, "target": target,
              "minimise": minimise, "maximise": maximise,
              "bounds": {k: list(v) for k, v in (bounds or {}).items()}, "solve_model": solve_model,
              "starts": starts, "seed": seed, **({"gp_kernel": gp_kernel} if method == "gp" else {})}
    prov = provenance("optimise fit", inputs={"results": results}, parameters=params)
    doc = gp_json(fit, prov) if method == "gp" else fit_json(fit, prov)
    if solved is not None:
        doc["solve"] = {k: v for k, v in solved.items() if k not in ("solution", "solutions", "solution_set")}
        doc["solution"] = solved["solution"]
        doc["solutions"] = solved["solutions"]
        doc["solution_set"] = solved.get("solution_set")
        doc["feasible"] = solved["feasible"]
    plots: list[Path] = []
    if plots_dir is not None:
        from gingercal.doe import plots as P

        pdir = Path(plots_dir)
        hold = solved["solution"]["factors"] if solved else None
        plots += P.surface_plots(fit, pdir, which=solve_model, hold=hold,
                                 target=goal.target if goal and goal.kind == "target" else None)
        plots += P.diagnostic_plots(fit, pdir, which=solve_model)
        if solved is not None:
            p = P.solution_set_plot(fit, solved, pdir)
            if p is not None:
                plots.append(p)
        doc["plots"] = [str(p) for p in plots]
    if json_path is not None:
        write_json(json_path, doc)
    return {"fit": fit, "document": doc, "solve": solved, "plots": plots}
