"""The outputs of a diagnosis: result.json, a gap chart (PNG) and a markdown report to paste into a paper."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from gingercal.io.atomic import atomic_write_bytes, atomic_write_text, write_json


def _stat_word(t: dict) -> str:
    return "means" if t.get("statistic", "mean") == "mean" else "spreads (SD)"


def _f(x: Any, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def _pc(x: Any) -> str:
    # a fraction as a percentage, "n/a" when not defined
    return "n/a" if x is None or not math.isfinite(x) else f"{_f(100 * x, 3)} %"


def _located(r: dict) -> str:
    # the held-out reduction where the gap is located, and where that is
    where = r.get("holdout_gap_located") or []
    if not where:
        return "no held-out gap located"
    return f"{_pc(r.get('holdout_gap_reduction_located', math.nan))} ({', '.join(where)})"


def gap_chart(diag, path: Path) -> Path:
    """Standardised gap per statistic for the baseline and the leading candidates; the ranking with 90 % intervals."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    doc = diag.doc
    rows = doc["gap_budget"]
    labels = [r["statistic"] + (" [H]" if r["role"] == "holdout" else "") for r in rows]
    series = [("baseline (calibrated)", [r["z"] for r in rows]),
              ("baseline re-fitted" + (" (simulated at its fit)" if rows and all(r.get("after_refit_simulated")
                                                                       for r in rows) else " (surrogate)"),
               [r["after_refit_z"] for r in rows])]
    for e, v in list(doc["verification"].items()):
        if e != "baseline_refit":
            series.append((f"{e} (simulated at fit)", [a["z"] for a in v["after"]]))
    ranking = doc["ranking"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, max(4.0, 0.45 * len(rows) + 1.5)),
                                 gridspec_kw={"width_ratios": [3, 2]})
    n = len(series)
    ypos = np.arange(len(rows))
    h = 0.8 / max(n, 1)
    for i, (name, z) in enumerate(series):
        zz = np.clip(np.nan_to_num(np.array(z, dtype=float), nan=0.0), -30, 30)
        ax.barh(ypos + (i - (n - 1) / 2) * h, zz, height=h, label=name)
    ax.axvspan(-2, 2, color="0.9", zorder=0, label="|z| < 2")
    ax.set_yticks(ypos)
    ax.set_yticklabels(labels, fontsize=8)
    ax.invert_yaxis()
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("z = (simulated - measured) / combined SE (clipped at ±30)")
    ax.set_title("Gap per statistic ([H] = held out)")
    if ranking:
        names = [r["effect"] for r in ranking]
        sc = np.array([r["score"] for r in ranking])
        lo = np.array([r["score_ci90"][0] for r in ranking])
        hi = np.array([r["score_ci90"][1] for r in ranking])
        yy = np.arange(len(names))
        err = np.vstack([np.nan_to_num(sc - lo), np.nan_to_num(hi - sc)])
        bx.barh(yy, sc, xerr=np.maximum(err, 0), color="tab:green", alpha=0.7, capsize=3)
        for k, r in enumerate(ranking):
            bx.annotate(f"P(best) {r['p_best']:.2f}", (0, k), xytext=(4, 9), textcoords="offset points",
                        fontsize=7, va="bottom")
        bx.set_yticks(yy)
        bx.set_yticklabels(names, fontsize=8)
        bx.invert_yaxis()
        bx.axvline(0, color="k", lw=0.8)
        bx.set_xlabel("score (chi-square gain), 90 % bootstrap interval")
        bx.set_title("Ranking of the candidate effects")
    else:
        bx.text(0.5, 0.5, "no effect examined", ha="center", transform=bx.transAxes)
        bx.set_axis_off()
    fig.suptitle(doc["verdict"]["text"][:160] + ("..." if len(doc["verdict"]["text"]) > 160 else ""), fontsize=8)
    fig.tight_layout()
    # under the figure (the saved image grows to hold it): inside the axes it covered the bars of the last
    # statistics, just below them it ran into the axis label of a short chart
    pos = ax.get_position()
    fig.legend(*ax.get_legend_handles_labels(), fontsize=7, loc="upper center", ncol=4, frameon=False,
               bbox_to_anchor=(pos.x0 + 0.5 * pos.width, 0.0))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def profile_chart(levels: dict, fits: dict, path: Path) -> Path:
    """Calibration chi-square profile of every candidate's parameter (its 95 % interval where it crosses min + 3.84)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gingercal.diagnose.effects import LIBRARY

    k = len(fits)
    cols = min(3, max(k, 1))
    rows = max(1, math.ceil(k / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    for ax, (e, f) in zip(axes.ravel(), fits.items()):
        eff = LIBRARY[e]
        if f.profile:
            us, chis = f.profile
            ax.plot(eff.from_fit(us), chis, "-")
            ax.axhline(min(chis) + 3.84, color="0.6", ls="--", lw=0.8)
            ax.axvline(float(eff.from_fit(f.u)), color="tab:red", lw=0.8)
            if eff.transform == "log":
                from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

                ax.set_xscale("log")
                # labels at the decades and at 2 and 5 only (the default labels every minor tick of a
                # span under a decade or two, and they overlap)
                ax.xaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
                ax.xaxis.set_minor_formatter(NullFormatter())
                ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
        ax.set_title(e, fontsize=9)
        ax.set_xlabel(f"{eff.parameter} ({eff.unit})", fontsize=7)
        ax.set_ylabel("calibration chi-square", fontsize=7)
    for ax in axes.ravel()[k:]:
        ax.set_axis_off()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def markdown(diag, study) -> str:
    doc = diag.doc
    v = doc["verdict"]
    L = [f"# Sim-to-real gap diagnosis: {doc['study']}", "", f"**Verdict.** {v['text']}", ""]
    L += ["## Where: the gap budget", "",
          "Baseline = the calibrated model as given. z = gap / sqrt(SE_measured² + SE_simulated²); z_meas = gap / "
          "SE of the measured mean; share = the statistic's part of the total squared standardised gap.", "",
          "| statistic | role | measured (95 % CI) | simulated (95 % CI) | gap | gap % | z | z_meas | share |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in doc["gap_budget"]:
        unit = "" if r["kind"] == "fraction" else r["unit"]  # a fraction of repeats has no unit
        L.append(f"| {r['statistic']} | {r['role']} | {_f(r['measured'])} ({_f(r['measured_ci95'][0])}, "
                 f"{_f(r['measured_ci95'][1])}) | {_f(r['simulated'])} ({_f(r['simulated_ci95'][0])}, "
                 f"{_f(r['simulated_ci95'][1])}) | {_f(r['gap'])} {unit} | {_f(r['gap_pct'], 3)} | "
                 f"{_f(r['z'], 3)} | {_f(r['z_measured'], 3)} | {_f(r['share'], 2)} |")
    loc = [r for r in doc["gap_budget"] if r.get("distribution")]
    if loc:
        L += ["", "Within the distributions (simulated minus measured quantiles; * = the 95 % bootstrap interval "
                  "excludes 0):", ""]
        for r in loc:
            d = r["distribution"]
            qs = ", ".join(f"q{int(q * 100)} {_f(x, 3)}{'*' if s else ''}"
                           for q, x, s in zip(d["quantiles"], d["difference"], d["differs"]))
            L.append(f"- {r['observation']}: {qs}; spread ratio sim/bench {_f(d['spread_ratio'], 3)} "
                     f"(F-test p {_f(d['spread_p'], 2)}); KS p {_f(d['ks_p'], 2)}")
    within = [r for r in doc["gap_budget"] if r.get("parts")]
    if within:
        L += ["", "Within the tests (simulated minus measured mean of each part; they localise, they do not enter "
                  "the fit):", ""]
        for r in within:
            L.append(f"- {r['observation']}: " + "; ".join(
                f"{p['part']} {_f(p['gap'], 3)} {r['unit']} (z {_f(p['z'], 2)})" for p in r["parts"]))
    b = doc["baseline"]
    g = doc["gap_test"]
    pr = "; ".join(f"{n} SD {_f(x['sd'], 3)} ({x['source']})" for n, x in doc["prior"].items())
    L += ["", "**The gap test** (on the {n} observed means, medians or fractions where the study says so; the SD statistics localise, they do not decide), after "
              "re-fitting {refit} under their calibration prior ({pr}): the likelihood ratio of the best candidate, "
              "{best}: Δχ² = {d} against χ²₁, Bonferroni over {m} candidates, p = {plrt}; the re-fitted baseline's "
              "χ² = {c} on {n} degrees of freedom, p = {pfit}. The gap's p = 2 · min of the two = {p}."
              .format(n=g["statistics"], refit=", ".join(b["refit"]), pr=pr, best=g["best"],
                      d=_f(g["delta_chi2"].get(g["best"], float("nan")), 3), m=g["candidates"], plrt=_f(g["p_lrt"], 3),
                      c=_f(g["chi2_baseline"], 3), pfit=_f(g["p_fit"], 3), p=_f(g["p"], 3)), ""]
    L += ["## Which: the candidate effects", "",
          "Each candidate re-fitted with the calibrated parameters on the calibration observations, then scored on "
          "the held-out ones (score = held-out chi-square improvement + calibration improvement - 2 per added "
          "parameter; 90 % parametric-bootstrap interval).", "",
          "Δχ² = the candidate's likelihood ratio on the means (gap test); fit p = its goodness of fit on the means; "
          "held-out gap reduction over the held-out means, simulated at the fitted point where verified; "
          "systematic = of the part of the gap beyond the noise (Σz² − n), with its one-sided 95 % lower bound; "
          "where located = over the held-out means with |z| beyond the Bonferroni 95 % bound before or after "
          "(a mean the candidate pushes out of the noise counts against it), with those means.", "",
          "| rank | effect | parameter | estimate (95 % CI) | score (90 % CI) | P(best) | Δχ² | fit p | held-out gap reduction "
          "| systematic | where located |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, r in enumerate(doc["ranking"], start=1):
        L.append(f"| {k} | {r['effect']} | {r['parameter']} | {_f(r['estimate'])} ({_f(r['ci95'][0])}, "
                 f"{_f(r['ci95'][1])}){' at bound' if r['ci_at_bound'] else ''} | {_f(r['score'], 3)} "
                 f"({_f(r['score_ci90'][0], 3)}, {_f(r['score_ci90'][1], 3)}) | {_f(r['p_best'], 2)} | "
                 f"{_f(r['delta_chi2_means'], 3)} | {_f(r['p_fit'], 2)} | {_pc(r['holdout_gap_reduction'])} | "
                 f"{_pc(r.get('holdout_gap_reduction_systematic', math.nan))} "
                 f"(≥ {_pc(r.get('holdout_gap_reduction_systematic_lower95', math.nan))}) | "
                 f"{_located(r)} |")
    if doc["unavailable_effects"]:
        L += [""] + [f"- not examined: {e}: {why}" for e, why in doc["unavailable_effects"].items()]
    if doc["plan"]["dropped"]:
        L += ["", f"The budget left out: {', '.join(doc['plan']['dropped'])}."]
    if doc["verification"]:
        L += ["", "## How far: simulated at the fitted points", "",
              "| model | statistic | measured | simulated | gap | gap % | z | surrogate error z |", "|---|---|---|---|---|---|---|---|"]
        for e, ver in doc["verification"].items():
            for a in ver["after"]:
                L.append(f"| {e} | {a['statistic']} | {_f(a['measured'])} | {_f(a['simulated'])} | {_f(a['gap'])} | "
                         f"{_f(a['gap_pct'], 3)} | {_f(a['z'], 3)} | {_f(a['surrogate_z'], 3)} |")
    if doc["discriminating_tests"]:
        t = doc["discriminating_tests"][0]
        L += ["", "## The test that would decide", "",
              f"Of the extra tests simulated under the two leading explanations, **{t['test']}** separates them best: "
              f"a bench test of {t['bench_repeats']} repeats would see their {_stat_word(t)} differ by "
              f"{_f(t['separation_z'], 3)} standard errors"
              + (f" (3 at about {t['repeats_for_decisive']} repeats, bench and simulation alike)."
                 if t.get("repeats_for_decisive") else "."), "",
              "| test | SE apart on the mean | on the SD | repeats for 3 SE |", "|---|---|---|---|"]
        L += [f"| {r['test']} | {_f(r['separation_mean_z'], 3)} | {_f(r['separation_sd_z'], 3)} | "
              f"{r['repeats_for_decisive'] if r.get('repeats_for_decisive') else '-'} |"
              for r in doc["discriminating_tests"]]
    if doc["can_conclude"]:
        L += ["", "## What these data can and cannot show", ""] + [f"- {c}" for c in doc["can_conclude"]]
    c = doc["cost"]
    L += ["", "## Cost", "", f"{c['simulations_run']} scene simulations run, {c['simulations_reused']} reused from the "
              f"cache; {_f(c['wall_seconds'], 3)} s wall. Effects examined: {', '.join(doc['plan']['effects']) or 'none'} "
              f"at {doc['plan']['levels']} levels each; {_repeats_text(study)} per point.", ""]
    return "\n".join(L) + "\n"


def _repeats_text(study) -> str:
    own = [f"{o.name} {o.repeats}" for o in study.observations if o.repeats is not None]
    return f"{study.repeats} repeats per observation" + (f" ({', '.join(own)})" if own else "")


def write_outputs(diag, study, options, levels, fits, base_fit, defs, y, sig) -> None:
    from gingercal.io.provenance import provenance

    out = Path(diag.out)
    out.mkdir(parents=True, exist_ok=True)
    inputs = {"study": study.path, "materials": study.materials, "shape": study.shape_path}
    if study.mesh is not None:
        inputs["mesh"] = study.mesh
    diag.doc["provenance"] = provenance("diagnose run", {k: v for k, v in inputs.items() if v is not None},
                                        diag.doc["options"])
    write_json(out / "result.json", diag.doc)
    gap_chart(diag, out / "gap.png")
    if fits:
        profile_chart(levels, fits, out / "profiles.png")
    atomic_write_text(out / "report.md", markdown(diag, study))


__all__ = ["gap_chart", "markdown", "profile_chart", "write_outputs"]
