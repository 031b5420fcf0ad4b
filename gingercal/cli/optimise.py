"""``gingercal optimise design|fit``: experimental designs, response-surface fits with ANOVA, numeric solve."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from gingercal import api
from gingercal.cli.console import console, err_console, note, table
from gingercal.errors import ConvergenceError, InputError

optimise_app = typer.Typer(help="Designs of experiments, response-surface fits and the numeric solve.",
                           no_args_is_help=True)


def _pairs(values: List[str] | None, option: str) -> dict[str, float]:
    from gingercal.doe.factors import parse_name_value

    return dict(parse_name_value(v, option) for v in (values or []))


def _ranges(values: List[str] | None, option: str) -> dict[str, tuple[float, float]]:
    out = {}
    for v in values or []:
        name, sep, spec = v.partition("=")
        lo, sep2, hi = spec.partition(":")
        try:
            if not sep or not sep2:
                raise ValueError
            out[name.strip()] = (float(lo), float(hi))
        except ValueError as exc:
            raise InputError(f"{option} {v!r}: expected NAME=LOW:HIGH") from exc
    return out


@optimise_app.command("design")
def design(
    kind: Optional[str] = typer.Argument(None, help="steepest-ascent, box-behnken, central-composite, factorial-2, "
                                          "factorial-3, plackett-burman or latin-hypercube (or 'kind' in the TOML)."),
    out: Path = typer.Option(..., "--out", "-o", help="Where to write the design CSV."),
    factor: Optional[List[str]] = typer.Option(None, "--factor", "-f", help="NAME=LOW:HIGH[:UNIT], repeatable."),
    # No square brackets in help texts: rich reads "[design]" as markup and prints nothing.
    config: Optional[Path] = typer.Option(None, "--config", help="Design TOML (a design table and one "
                                          "factors.NAME table per factor; docs/optimise.md)."),
    response: Optional[List[str]] = typer.Option(None, "--response", "-r", help="Response column(s) to leave empty (default y)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Seed of the random run order (default 0)."),
    centre_points: Optional[int] = typer.Option(None, "--centre-points", help="Centre runs (default: Design-Expert's)."),
    alpha: Optional[str] = typer.Option(None, "--alpha", help="Central composite axial distance: rotatable, face, or a number."),
    runs: Optional[int] = typer.Option(None, "--runs", help="Runs (Latin hypercube; Plackett–Burman 8/12/16/20/24)."),
    steps: Optional[int] = typer.Option(None, "--steps", help="Points on a steepest-ascent path."),
    start: Optional[List[str]] = typer.Option(None, "--start", help="Path start NAME=VALUE (with --step)."),
    step: Optional[List[str]] = typer.Option(None, "--step", help="Path step NAME=VALUE (with --start)."),
    randomise: Optional[bool] = typer.Option(None, "--randomise/--no-randomise", help="Random run order (default: yes, not for paths)."),
    from_path: Optional[Path] = typer.Option(None, "--from-path", help="A steepest-ascent results CSV: centre on its best step."),
    path_response: Optional[str] = typer.Option(None, "--path-response", help="The path's response column (with --from-path)."),
    target: Optional[float] = typer.Option(None, "--target", help="Target of the path's response (with --from-path)."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing design CSV."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write a JSON summary of the design here."),
) -> None:
    """Write a design CSV (run id, std order, run order, coded and actual levels, empty responses)."""
    from gingercal.doe.factors import parse_factor_option

    factors = [parse_factor_option(f) for f in factor or []]
    r = api.optimise_design(
        kind, out, factors=factors, config=config, responses=response or None, seed=seed,
        centre_points=centre_points, alpha=alpha, runs=runs, steps=steps, start=_pairs(start, "--start") or None,
        step=_pairs(step, "--step") or None, randomise=randomise, from_path=from_path, path_response=path_response,
        target=target, force=force,
    )
    d = r.design
    if r.path_choice is not None:
        pc = r.path_choice
        console.print(table(f"Steepest-ascent path {from_path}", ["step", f"error % vs {target:g}"],
                            [[i + 1, e] for i, e in enumerate(pc.errors_percent)]))
        console.print(f"step {pc.step} has the smallest error |y − T| / T: it is the new centre (coded 0), "
                      f"steps {pc.step - 1} and {pc.step + 1} the low and high levels")
    console.print(table("Factors", ["factor", "low (−1)", "centre (0)", "high (+1)", "unit"],
                        [[f.name, f.low, f.centre, f.high, f.unit] for f in d.factors]))
    names = [f.name for f in d.factors]
    order = sorted(range(d.n_runs), key=lambda i: d.run_order[i])
    rows = [[f"r{i + 1:03d}", i + 1, int(d.run_order[i]), d.point_type[i], *[float(v) for v in d.coded[i]],
             *[float(v) for v in d.actual[i]]] for i in order]
    console.print(table(f"{d.kind} design, {d.n_runs} runs (run order)",
                        ["run id", "std", "run", "type", *[f"{n} coded" for n in names], *names], rows))
    console.print(f"wrote {r.out}")
    if json_path is not None:
        from gingercal.cli.console import emit_json

        emit_json(json_path, {"format": "gingercal.design_summary", "format_version": 1, "provenance": r.provenance,
                              "design_csv": str(r.out), "kind": d.kind, "n_runs": d.n_runs,
                              "factors": [f.__dict__ for f in d.factors], "responses": r.responses})


def _anova_rows(anova: dict) -> list[list]:
    rows = []
    for src, v in anova.items():
        rows.append([src, v["ss"], v["df"], v["ms"], v["f"], v["p"]])
    return rows


@optimise_app.command("fit")
def fit(
    results: Path = typer.Argument(..., help="Results CSV (a design CSV with its response filled in, or any CSV)."),
    factors: str = typer.Option(..., "--factors", help="Comma-separated factor columns, e.g. e1,f3,f4."),
    response: str = typer.Option(..., "--response", help="The response column."),
    model: str = typer.Option("auto", "--model", help="auto (the fit summary's suggestion), linear, 2fi, quadratic, cubic."),
    alpha: float = typer.Option(0.1, "--alpha", help="Backward-elimination p-value to remove a term."),
    levels: Optional[List[str]] = typer.Option(None, "--levels", help="Coding NAME=LOW:HIGH (overrides the design file)."),
    target: Optional[float] = typer.Option(None, "--target", help="Solve for this response value."),
    minimise: bool = typer.Option(False, "--minimise", help="Solve for the smallest response."),
    maximise: bool = typer.Option(False, "--maximise", help="Solve for the largest response."),
    bounds: Optional[List[str]] = typer.Option(None, "--bounds", help="Solve bounds NAME=LOW:HIGH (default: design box)."),
    solve_model: str = typer.Option("full", "--solve-model", help="Model to solve and plot: full or reduced."),
    starts: int = typer.Option(64, "--starts", help="Seeded starts of the numeric search."),
    seed: int = typer.Option(0, "--seed", help="Seed of the search starts and the solution-set sample."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Write the gingercal.rsm_fit JSON here."),
    plots: Optional[Path] = typer.Option(None, "--plots", help="Write PNG plots into this folder."),
    method: str = typer.Option("rsm", "--method", help="rsm (polynomial response surface with ANOVA) or gp "
                               "(Gaussian-process surrogate; needs scikit-learn, the gp extra)."),
    gp_kernel: str = typer.Option("matern52", "--gp-kernel", help="GP kernel: matern52, rbf or quadratic+matern52."),
) -> None:
    """Fit summary, ANOVA, coefficients, reduced model, diagnostics; with a goal, the numeric solve.

    A target the model cannot reach inside the bounds exits with code 5 (after the tables and --json)."""
    names = [n.strip() for n in factors.split(",")]
    r = api.optimise_fit(results, names, response, model=model, alpha=alpha, levels=_ranges(levels, "--levels"),
                         target=target, minimise=minimise, maximise=maximise, bounds=_ranges(bounds, "--bounds"),
                         solve_model=solve_model, starts=starts, seed=seed, json_path=json_path, plots_dir=plots,
                         method=method, gp_kernel=gp_kernel)
    if method == "gp":
        _print_gp(r)
    else:
        _print_rsm(r, response)
    _print_solve(r, response, target)
    if json_path is not None:
        err_console.print(f"wrote {json_path}")
    sv = r["solve"]
    if sv is not None and not sv["feasible"]:
        # the nearest point is in the tables and the JSON; the exit code says the target was not met
        raise ConvergenceError(sv["message"])


def _print_gp(r) -> None:
    f, doc = r["fit"], r["document"]
    g = doc["gp"]
    console.print(table(f"Gaussian-process fit, {f.response} ({doc['n_runs']} runs)",
                        ["kernel", "signal SD", "noise SD", "quadratic-trend SD", "log marginal likelihood",
                         "LOO RMSE", "LOO Q²"],
                        [[g["kernel_kind"], g["signal_sd"], g["noise_sd"], g["trend_sd"],
                          g["log_marginal_likelihood"], g["loo_rmse"], g["loo_q2"]]], caption=g["kernel"]))
    console.print(table("Length scales (coded units; the design box is 2 wide)", list(g["length_scales_coded"]),
                        [list(g["length_scales_coded"].values())]))
    d = doc["loo"]
    console.print(table("Leave-one-out diagnostics (hyperparameters fixed)",
                        ["run", "actual", "LOO predicted", "residual", "LOO SD", "standardised"],
                        [[d["run_id"][i], d["actual"][i], d["predicted"][i], d["residual"][i], d["loo_sd"][i],
                          d["studentised_external"][i]] for i in range(len(d["run_id"]))]))
    for n in f.notes:
        note(n)


def _print_rsm(r, response: str) -> None:
    f, doc = r["fit"], r["document"]
    s = f.summary
    console.print(table(f"Fit summary: sequential model sum of squares [Type I], {response}",
                        ["source", "SS", "df", "MS", "F", "p", ""],
                        [[x["source"], x["ss"], x["df"], x["ms"], x["f"], x["p"],
                          "aliased" if x["aliased"] else ("suggested" if x["source"].startswith(s["suggested"] + " ") else "")]
                         for x in s["sequential"]]))
    console.print(table("Lack-of-fit tests", ["source", "SS", "df", "MS", "F", "p", ""],
                        [[x["source"], x["ss"], x["df"], x["ms"], x["f"], x["p"], "aliased" if x["aliased"] else ""]
                         for x in s["lack_of_fit"]]))
    console.print(table("Model summary statistics", ["source", "std dev", "R²", "adj R²", "pred R²", "PRESS", ""],
                        [[x["source"], x["std_dev"], x["r2"], x["adj_r2"], x["pred_r2"], x["press"],
                          "aliased" if x["aliased"] else ("suggested" if x["source"] == s["suggested"] else "")]
                         for x in s["model_summary"]]))
    coding = ", ".join(f"{n}: {lo:g}…{hi:g} ({src})" for n, lo, hi, src in zip(f.names, f.low, f.high, f.coding_source))
    for label, key in (("full", "full_model"), ("reduced", "reduced_model")):
        m = doc[key]
        if label == "reduced" and not f.removed:
            note(f"backward elimination (α = {f.alpha:g}) removed no term: the reduced model is the full model")
            break
        extra = f", removed {', '.join(f.removed)}" if label == "reduced" else ""
        console.print(table(f"ANOVA, {label} {f.order} model (partial SS, Type III){extra}",
                            ["source", "SS", "df", "MS", "F", "p"], _anova_rows(m["anova"]),
                            caption=f"coding {coding}"))
        console.print(table(
            f"Fit statistics, {label} model", ["std dev", "mean", "CV %", "R²", "adj R²", "pred R²", "adeq precision", "PRESS"],
            [[m["std_dev"], m["mean"], m["cv_percent"], m["r2"], m["adj_r2"], m["pred_r2"], m["adeq_precision"], m["press"]]]))
        console.print(table(
            f"Coefficients, {label} model", ["term", "coded", "SE", "95 % CI", "VIF", "actual", "SE (actual)", "95 % CI (actual)"],
            [[c["term"], c["coded"], c["se"], c["ci95"], c["vif"], c.get("actual"), c.get("actual_se"), c.get("actual_ci95")]
             for c in m["coefficients"]]))
    d = doc["full_model"]["diagnostics"]
    console.print(table("Diagnostics, full model",
                        ["run", "actual", "predicted", "residual", "leverage", "ext. stud. resid.", "Cook's D"],
                        [[d["run_id"][i], d["actual"][i], d["predicted"][i], d["residual"][i], d["leverage"][i],
                          d["studentised_external"][i], d["cooks_distance"][i]] for i in range(len(d["run_id"]))]))
    for n in f.notes:
        note(n)


def _print_solve(r, response: str, target) -> None:
    f = r["fit"]
    sv = r["solve"]
    if sv is not None:
        sol = sv["solution"]
        title = "Recommended solution" if sv["feasible"] else "Target not reachable: nearest point"
        which = "GP" if f.order == "gp" else f"{sv['model']} model"
        console.print(table(f"{title} ({which})",
                            [*f.names, "predicted", "95 % PI", "desirability", "sensitivity"],
                            [[*[sol["factors"][n] for n in f.names], sol["predicted"], sol["prediction_interval"],
                              sol["desirability"], sol["sensitivity"]]], caption=sv["rule"]))
        n_sol = len(sv["solutions"])
        shown = f" ({n_sol})" if n_sol <= 10 else f": 10 of {n_sol} (all in --json)"
        console.print(table(f"Distinct solutions of the multi-start search{shown}",
                            [*f.names, "predicted", "desirability", "sensitivity"],
                            [[*[x["factors"][n] for n in f.names], x["predicted"], x["desirability"], x["sensitivity"]]
                             for x in sv["solutions"][:10]]))
        if sv.get("solution_set"):
            console.print(f"solution set: {sv['solution_set']['n']} points on {response} = {target:g} inside the bounds")
        if sv.get("reachable") and sv["feasible"]:
            lo, hi = sv["reachable"]
            console.print(f"the {which} reaches {lo:.6g} to {hi:.6g} inside the bounds")
        pl = sv.get("plausible")
        if pl and sv["feasible"]:
            rng = ", ".join(f"{n} {v[0]:.4g}…{v[1]:.4g}" for n, v in pl["factor_ranges"].items() if v)
            console.print(f"parameter uncertainty: {100 * pl['fraction']:.3g} % of the bounds cannot be told from "
                          f"the target by the model (T inside the 95 % CI of the mean)" + (f": {rng}" if rng else ""))
    for p in r["plots"]:
        err_console.print(f"wrote {p}")


def register(app: typer.Typer) -> None:
    app.add_typer(optimise_app, name="optimise")
    # `optimise search` (GP sequential design) is its own module; it adds its command to optimise_app
    from gingercal.cli import optimise_sequential

    optimise_sequential.register(app)
