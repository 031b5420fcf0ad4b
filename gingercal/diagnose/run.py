"""``gingercal diagnose run``: the gap budget, the effect ranking, and how far the gap shrinks.

The steps (docs/diagnose.md):

1. **Baseline**: every observation simulated at the calibrated model; the gap budget per observation
   (measured and simulated means with their errors, the gap, standardised gaps, its share), with the
   simulation and measurement noise separated and the distributions compared quantile by quantile.
2. **Sensitivities** of every statistic to the re-fitted calibrated parameters (finite differences,
   common random numbers).
3. **Candidates**: each effect of the library simulated at a few levels of its parameter; a response
   surface per statistic; re-fit (parameter and calibrated ones) on the calibration observations;
   prediction of the held-out ones; a score (held-out and penalised calibration χ² improvement); a
   parametric bootstrap of the whole ranking.
4. **Verification**: the leading candidates simulated at their fitted points: the gap after, in the
   observable's units, and the surrogate error (response surface vs simulation at the same point).
5. **The discriminating test**: candidate extra tests simulated under the two leading explanations;
   the one a bench test of the study's size would separate best, on its mean or its spread, and the
   repeats a decisive (3 SE) separation needs.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from gingercal.diagnose import analysis as A
from gingercal.diagnose.effects import LIBRARY, EffectUnavailable, get_effect
from gingercal.diagnose.model import (
    PROPERTY_BOUNDS, Evaluator, ModelSpec, Point, build_context, calibrated_theta, observation_key, refit_prior_sd,
)
from gingercal.diagnose.study import Observation, Study, read_study
from gingercal.errors import InputError

FORMAT = "gingercal.diagnosis"
FORMAT_VERSION = 1

#: Relative finite-difference step of the sensitivities (and its floor, in the parameter's unit).
FD_STEP = 0.05
FD_FLOOR = 0.01
#: Most rounds of simulation at the leaders' fitted points: each corrects the surrogate by the error seen there and
#: re-fits; the last (or the first that moved no leader by more than a tenth of its interval) is the verification.
REFINE_ROUNDS = 3
#: Default effects examined (the whole library).
DEFAULT_EFFECTS = tuple(LIBRARY)


@dataclass(frozen=True)
class DiagnoseOptions:
    """Options of a diagnosis.

    Attributes
    ----------
    effects : tuple of str
        Library effects to examine.
    levels : int
        Simulated levels of each effect's parameter (>= 3).
    budget : int or None
        Most scene simulations (repeats) to run; None: as many as the plan needs.
    verify : int
        Most leading candidates simulated (and refined) at their fitted points; those whose surrogate score is
        within 10 of the best are.
    extra_tests : bool
        Look for the discriminating extra test.
    alpha : float
        Significance level of the gap and fit tests.
    bootstrap : int
        Parametric bootstrap draws of the ranking.
    seed : int
        Seed of the bootstraps (the simulations use the study's seed).
    """

    effects: tuple = DEFAULT_EFFECTS
    levels: int = 4
    budget: int | None = None
    verify: int = 3
    extra_tests: bool = True
    alpha: float = 0.05
    bootstrap: int = 200
    seed: int = 0

    def __post_init__(self) -> None:
        for e in self.effects:
            get_effect(e)
        if not (isinstance(self.levels, int) and self.levels >= 3):
            raise InputError(f"diagnose: levels must be an integer >= 3, found {self.levels!r}")
        if self.budget is not None and not (isinstance(self.budget, int) and self.budget > 0):
            raise InputError(f"diagnose: --budget must be a positive number of simulations, found {self.budget!r}")
        if not (0 < self.alpha < 0.5):
            raise InputError(f"diagnose: alpha must be in (0, 0.5), found {self.alpha}")
        if self.verify < 0 or self.bootstrap < 20:
            raise InputError("diagnose: verify must be >= 0 and bootstrap >= 20")


@dataclass
class Plan:
    """What the budget buys: effects examined, levels each, verification and extra-test simulations."""

    effects: list
    levels: int
    verify: int
    extra_tests: bool
    per_point: int
    needed: int
    dropped: list = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def extra_test_menu(study: Study) -> list[Observation]:
    """Tests the study does not have that could tell explanations apart: each of the study's tests of a scene
    under other conditions (a drop from another height, a tilt or roll the other way), every one of the scene's
    observations taken as the prototype in turn, so that the conditions they carry (a lying release, a second
    incline) combine with each variation.  Each is simulated with its prototype's repeats and judged at its
    bench's size."""
    from gingercal.scenes.base import options_from_mapping
    from gingercal.scenes.runner import get_scene

    def resolved(scene: str, opts: dict) -> dict:
        return dataclasses.asdict(options_from_mapping(get_scene(scene)[1], opts, scene))

    def norm(scene: str, opts: dict) -> tuple:
        return scene, tuple(sorted(resolved(scene, opts).items()))

    variations = {
        "drop": [(f"drop from {h * 1000:.0f} mm", {"drop_height": h}) for h in (0.1, 0.8, 1.2)],
        "tilt": [("tilt, long axis across the slope", {"long_axis": "across"}),
                 ("tilt, long axis downhill", {"long_axis": "downhill"})],
        "roll": [("roll on a 30 deg incline", {"incline_deg": 30.0}), ("roll, long axis downhill", {"long_axis": "downhill"})],
        "repose": [("pile lifted at 0.1 m/s", {"lift_speed": 0.1})],
    }
    seen = {norm(o.scene, o.options) for o in study.observations}
    out = []
    for o in study.observations:
        if o.scene not in variations:
            continue
        defaults = resolved(o.scene, {})
        for title, opts in variations[o.scene]:
            options = dict(o.options, **opts)
            key = norm(o.scene, options)
            if key in seen:
                continue
            seen.add(key)
            full = resolved(o.scene, options)
            kept = [f"{k} {_g(v)}" for k, v in full.items() if k not in opts and v != defaults[k]]
            label = title + (f" ({', '.join(kept)})" if kept else "")
            out.append(Observation(f"extra: {label}", o.scene, o.observable, "holdout", options, o.measured, True,
                                   label, repeats=o.repeats))
    return out


def make_plan(study: Study, options: DiagnoseOptions, available: Sequence[str], menu_repeats: int) -> Plan:
    """The simulations each part costs; parts dropped (in a stated order) until the budget holds.
    ``menu_repeats``: the simulated repeats of one model over the extra-test menu (its tests' repeats summed)."""
    per_point = sum(study.observation_repeats)
    P = len(study.refit)

    def needed(effects, levels, verify, extra):
        # the off level of an effect that has one is the baseline (simulated once)
        lv = sum(levels - (1 if LIBRARY[e].off is not None else 0) for e in effects)
        ver = REFINE_ROUNDS * (verify + 1) if verify else 0  # the leaders and the re-fitted baseline, each round
        return per_point * (1 + P + lv + ver) + (2 * menu_repeats if extra else 0)

    effects, levels, verify, extra = list(available), options.levels, options.verify, options.extra_tests and menu_repeats > 0
    dropped: list[str] = []
    if options.budget is not None:
        steps = []
        while needed(effects, levels, verify, extra) > options.budget:
            if extra:
                extra = False
                steps.append("extra tests")
            elif verify > 1:
                verify -= 1
                steps.append("a verification")
            elif levels > 3:
                levels -= 1
                steps.append(f"levels to {levels}")
            elif verify > 0:
                verify = 0
                steps.append("verification")
            elif effects:
                dropped.append(effects.pop())
            else:
                raise InputError(f"diagnose: a budget of {options.budget} simulations does not even buy the baseline "
                                 f"and sensitivities ({per_point * (1 + P)}); raise --budget")
        dropped = steps + [f"effect {e}" for e in dropped]
    return Plan(effects, levels, verify, extra, per_point, needed(effects, levels, verify, extra), dropped)


def _measured_stats(o: Observation, rng: np.random.Generator) -> dict[str, float]:
    m = o.measured
    if m.values is None:
        return A.summary_stats(m.mean, m.sd, m.n)
    return A.repeat_stats(m.values, rng, threshold=o.threshold)


def _stat_defs(study: Study) -> list[A.StatDef]:
    from gingercal.scenes.runner import get_scene

    defs = []
    for o in study.observations:
        unit = get_scene(o.scene)[0].OBSERVABLES[o.observable][0]
        defs.append(A.StatDef(o.name, o.statistic, o.role, unit, o.threshold))
        if o.compares_spread:
            defs.append(A.StatDef(o.name, "sd", o.role, unit))
    return defs


def _sim_vectors(defs, values_by_obs: dict[str, np.ndarray], rng, noise: dict[str, float]) -> tuple[np.ndarray, np.ndarray, dict]:
    """Simulated statistics; the spread of an observation with stated measurement noise is that of the simulation
    plus the noise (sqrt(SD² + noise²)), and its fraction beyond a threshold the one the noisy bench would count:
    what the bench would have seen of it."""
    thresholds = {d.obs: d.threshold for d in defs if d.threshold is not None}
    per = {}
    for name, v in values_by_obs.items():
        e = noise.get(name, 0.0)
        st = A.repeat_stats(v, rng, threshold=thresholds.get(name), noise=e)
        if e > 0 and math.isfinite(st["sd"]):
            tot = math.sqrt(st["sd"] ** 2 + e ** 2)
            st = dict(st, sd=tot, se_sd=st["se_sd"] * st["sd"] / tot)
        per[name] = st
    y, se = A.stat_vector(defs, per)
    return y, se, per


def _check_effect(spec: ModelSpec, study: Study, effect: str) -> str | None:
    """None when the effect can be switched on for every observation, else the reason it cannot."""
    e = LIBRARY[effect]
    if e.scenes is not None and not any(o.scene in e.scenes for o in study.observations):
        return f"effect {effect} acts on {', '.join(e.scenes)} scenes only, and the study has none"
    probe = e.upper if e.off is None or e.upper != e.off else e.lower
    if effect == "resolution":  # re-filling is the run's work; only the inputs are checked here
        return None if study.mesh is not None else "the study names no scan mesh (mesh = ...) to re-fill"
    try:
        for o in study.observations:
            build_context(spec, observation_key(o), Point("probe", effect, float(probe)), 1, 0)
    except EffectUnavailable as exc:
        return str(exc)
    return None


@dataclass
class Diagnosis:
    """The result of ``diagnose`` (format ``gingercal.diagnosis``, see docs/formats.md)."""

    doc: dict
    out: Path | None = None

    @property
    def verdict(self) -> dict:
        return self.doc["verdict"]


def diagnose(study: Study | str | os.PathLike, out: str | os.PathLike | None = None,
             options: DiagnoseOptions = DiagnoseOptions(), cache: str | os.PathLike | None = None,
             scheduler: str | None = None, cluster: str | None = None, workers: int | None = None,
             progress: Callable[[dict], None] | None = None) -> Diagnosis:
    """Diagnose the sim-to-real gap of ``study``; with ``out``, write result.json, report.md and gap.png there.

    Parameters
    ----------
    study : Study or path of a study file
    out : path or None
    options : DiagnoseOptions
    cache : path or None
        Run cache shared between diagnoses (default ``out/runs``); identical runs are never repeated.
    scheduler, cluster, workers
        The batch runner's executor (``gingercal optimise run``'s options).
    progress : callable(dict) or None
        ``{"stage", "done", "total"}`` as the runs finish.
    """
    t_start = time.perf_counter()
    if not isinstance(study, Study):
        study = read_study(study)
    out_path = Path(out) if out is not None else None
    if cache is None:
        if out_path is None:
            raise InputError("diagnose: give an output folder or a run cache folder")
        cache = out_path / "runs"
    cache = Path(cache)
    spec = ModelSpec.of(study, cache)
    theta = calibrated_theta(study)
    names = list(theta)
    theta0 = np.array([theta[n] for n in names])
    rng = np.random.default_rng([options.seed, 1])
    defs = _stat_defs(study)
    S = len(defs)
    cal = np.array([d.role == "calibration" for d in defs])
    measured = {o.name: _measured_stats(o, rng) for o in study.observations}
    noise = {o.name: o.measured.noise_sd for o in study.observations}
    y, sig = A.stat_vector(defs, measured)

    available, unavailable = [], {}
    for e in options.effects:
        why = _check_effect(spec, study, e)
        if why is None:
            available.append(e)
        else:
            unavailable[e] = why
    menu = extra_test_menu(study) if options.extra_tests else []
    plan = make_plan(study, options, available, sum(_menu_repeats(study, menu)))

    stage = {"name": "", "done": 0, "total": 0}

    def batch_progress(folder: str, status: str, done: int, total: int) -> None:
        if progress is not None:
            progress({"stage": stage["name"], "status": status, "done": done, "total": total, "run": folder})

    ev = Evaluator(spec, study.observations, study.observation_repeats, study.seed, cache, scheduler, cluster, workers,
                   batch_progress)
    th0 = tuple(sorted(theta.items()))

    def point(label: str, effect: str | None = None, value: float | None = None, dth: np.ndarray | None = None) -> Point:
        if dth is None:
            return Point(label, effect, value, th0)
        return Point(label, effect, value, tuple(sorted((n, float(theta[n] + d)) for n, d in zip(names, dth))))

    # 1-2: baseline and sensitivities
    stage["name"] = "baseline and sensitivities"
    steps = np.maximum(FD_STEP * np.abs(theta0), FD_FLOOR)
    pts = [point("baseline")]
    for j, n in enumerate(names):
        d = np.zeros(len(names))
        d[j] = steps[j]
        pts.append(point(f"d_{n}", dth=d))
    res = ev.run(pts)
    obs_names = [o.name for o in study.observations]
    y0, se0, base_per = _sim_vectors(defs, {o: res[("baseline", o)] for o in obs_names}, rng, noise)
    J = np.zeros((S, len(names)))
    se_J = np.zeros((S, len(names)))
    for j, n in enumerate(names):
        yj, sej, _ = _sim_vectors(defs, {o: res[(f"d_{n}", o)] for o in obs_names}, rng, noise)
        J[:, j] = (yj - y0) / steps[j]
        se_J[:, j] = np.sqrt(sej ** 2 + se0 ** 2) / steps[j]
    lo = np.array([PROPERTY_BOUNDS[n.split(".")[1]][0] for n in names]) - theta0
    hi = np.array([PROPERTY_BOUNDS[n.split(".")[1]][1] for n in names]) - theta0
    prior = refit_prior_sd(study)
    tau = np.array([prior[n][0] for n in names])
    lin = A.Linearisation(y0, se0, np.nan_to_num(J), np.nan_to_num(se_J), theta0, tau, lo, hi)
    base_fit = A.fit_candidate("baseline", y, sig, cal, lin, None)

    # 3: candidates
    levels: dict[str, tuple] = {}
    effect_info: dict[str, dict] = {}
    for e in plan.effects:
        eff = LIBRARY[e]
        stage["name"] = f"effect {e}"
        vals = eff.levels(plan.levels)
        pts = [point(f"{e}={v:.6g}", e, float(v)) for v in vals if eff.off is None or v != eff.off]
        r = ev.run(pts)
        Ys, SEs = [], []
        for v in vals:
            if eff.off is not None and v == eff.off:
                Ys.append(y0)
                SEs.append(se0)
            else:
                yv, sev, _ = _sim_vectors(defs, {o: r[(f"{e}={v:.6g}", o)] for o in obs_names}, rng, noise)
                Ys.append(yv)
                SEs.append(sev)
        levels[e] = (eff.to_fit(vals), np.array(Ys), np.array(SEs))
        effect_info[e] = {"levels": [float(v) for v in vals]}
    surfaces = {e: A.Surface.fit(*levels[e]) for e in levels}
    raw_surfaces = dict(surfaces)  # the gap test uses the surrogates as simulated, before any verification
    fits = {e: A.fit_candidate(e, y, sig, cal, lin, surfaces[e], n_params=1) for e in levels}
    first = sorted(fits, key=lambda e: -A.score(fits[e], base_fit))

    # 4: the leaders (and the re-fitted baseline) simulated at their fitted points; the error the simulation
    # shows there corrects the surrogate and the fit is repeated (a Newton step); the last round is the
    # verification the "how far" figures come from
    # the candidates within reach of the best surrogate score (Δscore < 10) are all simulated: a surrogate fit that
    # is never checked must not outrank one that was
    best_score = A.score(fits[first[0]], base_fit) if first else 0.0
    lead = [e for e in first[: plan.verify] if A.score(fits[e], base_fit) >= best_score - 10.0] or first[:1]
    lead = lead if plan.verify else []
    lin_b = lin
    verified: dict[str, dict] = {}
    stage["name"] = "verification"
    rounds = 0
    prev_u: dict[str, float] = {}
    for rnd in range(REFINE_ROUNDS if lead else 0):
        rounds = rnd + 1
        vpts = {e: point(f"fit{rnd}_{e}", e, float(LIBRARY[e].from_fit(fits[e].u)), fits[e].dtheta) for e in lead}
        vpts["baseline_refit"] = point(f"fit{rnd}_baseline", dth=base_fit.dtheta)
        r = ev.run(list(vpts.values()))
        # converged when the last correction moved every leader by less than a tenth of its interval
        converged = rnd > 0 and all(abs(fits[e].u - prev_u[e]) <= 0.1 * max(fits[e].u_ci[1] - fits[e].u_ci[0], 1e-12)
                                    for e in lead)
        prev_u = {e: fits[e].u for e in lead}
        for e, p in vpts.items():
            yv, sev, per = _sim_vectors(defs, {o: r[(p.label, o)] for o in obs_names}, rng, noise)
            f = base_fit if e == "baseline_refit" else fits[e]
            err = yv - f.pred
            floor = 1e-9 * np.maximum(np.abs(y), 1e-12)
            zs = err / np.sqrt(sev ** 2 + f.pred_se ** 2 + floor ** 2)
            z_after = (y - yv) / np.sqrt(sig ** 2 + sev ** 2)
            verified[e] = {"point": p.to_json(), "stats": yv, "se": sev, "per_obs": per, "surrogate_z": zs,
                           "z_after": z_after, "values": {o: r[(p.label, o)] for o in obs_names}, "round": rnd + 1}
            if rnd == REFINE_ROUNDS - 1 or converged:
                continue
            ok = np.isfinite(err)
            if e == "baseline_refit":
                lin_b = dataclasses.replace(lin_b, y0=np.where(ok, lin_b.y0 + err, lin_b.y0),
                                            se0=np.where(ok, sev, lin_b.se0))
            else:
                surfaces[e] = surfaces[e].corrected(np.where(ok, err, 0.0), np.where(ok, sev, 0.0))
        if converged:
            break
        if rnd < REFINE_ROUNDS - 1:
            base_fit = A.fit_candidate("baseline", y, sig, cal, lin_b, None)
            for e in lead:
                fits[e] = A.fit_candidate(e, y, sig, cal, lin, surfaces[e], n_params=1)
    scores = {e: A.score(f, base_fit) for e, f in fits.items()}
    order = sorted(scores, key=lambda e: -scores[e])
    boot_levels = {}
    for e, (u, Y, SE) in levels.items():
        sf = surfaces[e]
        boot_levels[e] = (u, Y + (sf.offset if sf.offset is not None else 0.0), SE)
    boot = A.bootstrap_ranking(y, sig, cal, lin_b, boot_levels, {e: 1 for e in levels},
                               np.random.default_rng([options.seed, 2]), b=options.bootstrap) if levels else None
    p_best = boot.p_best() if boot else {}

    # verdict: the gap test on the mean statistics (the SD statistics localise, they do not decide)
    n_cal = int(cal.sum())
    p_eff = min(len(names), n_cal)
    dof = S - p_eff
    means = np.array([d.location for d in defs])
    offs = {e: (None if LIBRARY[e].off is None else float(LIBRARY[e].to_fit(LIBRARY[e].off))) for e in raw_surfaces}
    gt = A.gap_test(y, sig, means, lin, raw_surfaces, offs)
    p_gap = gt.p
    significant = p_gap < options.alpha
    hold = ~cal
    hold_m = hold & means
    z_cal = (y - y0) / np.sqrt(A.var_floor(sig ** 2 + se0 ** 2, y))  # the calibrated model as given
    ranking = []
    for e in order:
        f = fits[e]
        i = boot.names.index(e) if boot else 0
        ci = boot.interval(i) if boot else (math.nan, math.nan)
        p_pos = float(np.mean(boot.scores[:, i] > 0)) if boot else math.nan
        # how far the held-out gap shrinks: against the calibrated model as given (the gap budget's "before"),
        # and against the re-fitted baseline (what re-calibration alone does)
        red = _reduction(f.z, z_cal, hold_m)
        red_sim = _simulated_reduction(verified[e], {"z_after": z_cal}, hold_m) if e in verified else math.nan
        red_r = _reduction(f.z, base_fit.z, hold_m)
        red_r_sim = (_simulated_reduction(verified[e], verified.get("baseline_refit"), hold_m) if e in verified
                     else math.nan)
        past_noise, where = _past_noise(verified[e]["z_after"] if e in verified else f.z, z_cal, hold_m)
        eff = LIBRARY[e]
        ranking.append({
            "effect": e, "title": eff.title, "score": scores[e], "score_ci90": list(ci), "p_best": p_best.get(e, math.nan),
            "p_score_positive": p_pos, "parameter": eff.parameter, "unit": eff.unit,
            "estimate": float(eff.from_fit(f.u)), "ci95": [float(eff.from_fit(f.u_ci[0])), float(eff.from_fit(f.u_ci[1]))],
            "ci_at_bound": f.u_at_bound, "estimate_at_bound": _estimate_at_bound(eff, f.u),
            "refit": {n: float(theta[n] + d) for n, d in zip(names, f.dtheta)},
            "chi2_calibration": f.chi2_cal, "chi2_holdout": f.chi2_hold, "chi2_all": f.chi2_all,
            "p_fit": gt.p_candidate_fit(e), "p_fit_all_statistics": A.chi2_p(f.chi2_all, dof - 1),
            "delta_chi2_means": gt.delta[e], "p_lrt": min(1.0, len(gt.delta) * A.chi2_p(gt.delta[e], 1)),
            "holdout_gap_reduction": red_sim if math.isfinite(red_sim) else red,
            "holdout_gap_reduction_predicted": red, "holdout_gap_reduction_simulated": red_sim,
            **past_noise, "holdout_gap_located": [d.label for d, w in zip(defs, where) if w],
            "holdout_gap_reduction_over_refit": red_r_sim if math.isfinite(red_r_sim) else red_r,
            "refined_by_simulation": e in lead, **effect_info[e]})
    verdict = _verdict(significant, gt, ranking, options.alpha, bool(hold_m.any()))

    # 5: the discriminating test
    discrimination = []
    if plan.extra_tests and menu:
        stage["name"] = "extra tests"
        pair = [r["effect"] for r in ranking[:2]] if len(ranking) >= 2 else [r["effect"] for r in ranking] + ["baseline"]
        if len(pair) == 2 and significant:
            discrimination = _discriminate(study, spec, cache, menu, pair, ranking, base_fit, theta, names, ev, rng)

    # gap budget (baseline at the calibrated point, no re-fit)
    budget_rows = _gap_budget(study, defs, y, sig, y0, se0, base_fit, fits, verified, measured, base_per, res, rng,
                              ev.parts)
    doc = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "study": study.title,
        "verdict": verdict, "gap_budget": budget_rows,
        "gap_test": gt.to_json(),
        "prior": {n: {"sd": prior[n][0], "source": prior[n][1]} for n in names},
        "baseline": {"chi2_all": base_fit.chi2_all, "chi2_calibration": base_fit.chi2_cal,
                     "chi2_holdout": base_fit.chi2_hold, "dof": dof, "p": p_gap,
                     "refit": {n: float(theta[n] + d) for n, d in zip(names, base_fit.dtheta)}},
        "ranking": ranking,
        "verification": {e: {"point": v["point"], "surrogate_error_max_abs_z": float(np.nanmax(np.abs(v["surrogate_z"]))),
                             "holdout_gap_reduction": _simulated_reduction(v, {"z_after": z_cal}, hold_m),
                             **_past_noise(v["z_after"], z_cal, hold_m)[0],
                             "holdout_gap_reduction_over_refit": _simulated_reduction(v, verified.get("baseline_refit"),
                                                                                      hold_m),
                             "after": _after_rows(defs, y, v)} for e, v in verified.items()},
        "discriminating_tests": discrimination,
        "unavailable_effects": unavailable,
        "statistics": [dataclasses.asdict(d) for d in defs],
        "calibrated": theta, "sensitivities": {"names": names, "step": steps.tolist(), "J": J.tolist()},
        "plan": plan.to_json() | {"refinement_rounds": rounds},
        "cost": {"simulations_run": ev.simulations, "simulations_reused": ev.reused,
                 "batch_wall_seconds": ev.wall_s, "wall_seconds": time.perf_counter() - t_start},
        "options": dataclasses.asdict(options),
        "can_conclude": _conclusions(study, defs, cal, names, significant, ranking, verdict, prior,
                                     _deciding_line(discrimination, plan, options, len(menu))),
        "library": [LIBRARY[e].describe() for e in options.effects],
    }
    far = [f"{r['statistic']} ({r['gap_pct']:+.0f} %)" for r in budget_rows
           if r["kind"] != "sd" and math.isfinite(r["gap_pct"]) and abs(r["gap_pct"]) > 30]
    if far:
        doc["can_conclude"].append(
            f"The calibrated model misses {', '.join(far)}: a calibration problem before it is a model-form one "
            "(the re-fit is linear and held by its prior, it cannot close gaps this large). Calibrate the model "
            "against these tests by simulation first (gingercal calibrate ... --inverse) and diagnose the "
            "re-calibrated model; until then the ranking says which effect helps most, not which one is missing.")
    noisy = _noise_limited(budget_rows, study)
    if noisy:
        doc["can_conclude"].append(
            "Simulation noise, not the bench's, limits the gap of " + ", ".join(
                f"{r['statistic']} (simulated SE {r['se_ratio']:.1f}x the measured at {r['repeats']} repeats; "
                f"~{r['repeats_to_match']} would match it)" for r in noisy)
            + ": its gap test and held-out reduction see the simulated noise. Raise that observation's repeats "
            "(repeats = N in its [[observation]]; a cheap scene costs little).")
        doc["noise_limited"] = noisy
    bad = [e for e, v in doc["verification"].items() if v["surrogate_error_max_abs_z"] > 3]
    if bad:
        doc["can_conclude"].append(
            f"The response surfaces and the linear re-fit disagree with the simulation at the fitted point of "
            f"{', '.join(bad)} by more than 3 standard errors: the re-fit moved beyond where its linearisation "
            "holds. Re-calibrate the model first (gingercal calibrate --inverse) so that the baseline gap is small, "
            "then diagnose again; until then read the simulated 'how far' figures, not the predicted ones.")
    diag = Diagnosis(doc, out_path)
    if out_path is not None:
        from gingercal.diagnose.report import write_outputs

        write_outputs(diag, study, options, levels, fits, base_fit, defs, y, sig)
    return diag


def _verdict(significant: bool, gt: A.GapTest, ranking: list, alpha: float, has_holdout: bool) -> dict:
    p_gap = gt.p
    stat = (f"gap test p = {p_gap:.3g}: the largest candidate likelihood ratio, {gt.best}'s "
            f"Δχ² = {gt.delta.get(gt.best, math.nan):.3g}, p = {gt.p_lrt:.3g} over {len(gt.delta)} candidates; "
            f"re-fitted baseline χ² = {gt.chi2_base:.3g} on {gt.n} means, p = {gt.p_fit:.3g}")
    if not significant:
        return {"kind": "no_significant_gap", "p_gap": p_gap,
                "text": f"No significant gap: the calibrated model is consistent with every observed mean ({stat}; "
                        f"alpha {alpha}); no effect is needed."}
    if not ranking:
        return {"kind": "no_candidate", "p_gap": p_gap, "text": f"A significant gap ({stat}), and no effect could be "
                                                                 "examined."}
    best = ranking[0]
    explains = (best["p_fit"] >= alpha and best["p_score_positive"] >= 0.95 and best["p_lrt"] < alpha and
                (not has_holdout or not math.isfinite(best["holdout_gap_reduction"]) or best["holdout_gap_reduction"] >= 0.5))
    if not explains:
        return {"kind": "no_candidate", "p_gap": p_gap, "best_tried": best["effect"],
                "text": f"A significant gap ({stat}) that no candidate explains: the best-ranked, {best['effect']}, "
                        f"leaves a fit p = {best['p_fit']:.3g} on the means, its own likelihood ratio p = "
                        f"{best['p_lrt']:.3g}, P(score > 0) = {best['p_score_positive']:.2f} and a held-out gap "
                        f"reduction of {_pct(best['holdout_gap_reduction'])}. The cause is outside the library."}
    pinned = best.get("estimate_at_bound")
    if pinned:
        return {"kind": "no_candidate", "p_gap": p_gap, "best_tried": best["effect"], "pinned": pinned,
                "text": f"A significant gap ({stat}) that no candidate explains within its range: the best-ranked, "
                        f"{best['effect']}, fits only pinned at the {pinned} bound of its range ({best['parameter']} = "
                        f"{best['estimate']:.4g} {best['unit']}; held-out gap reduction "
                        f"{_pct(best['holdout_gap_reduction'])}). The data ask for more of it than its physical range "
                        "gives, so it is a direction, not a cause: the cause is more likely outside the library (or "
                        "this effect acts far beyond the range the library allows it)."}
    rivals = [r["effect"] for r in ranking[1:] if r["p_best"] >= 0.1 or
              (math.isfinite(r["score_ci90"][1]) and r["score_ci90"][1] >= best["score_ci90"][0] and r["score"] > 0
               and r["p_fit"] >= alpha)]
    if best["p_best"] < 0.8 and rivals:
        return {"kind": "ambiguous", "p_gap": p_gap, "candidates": [best["effect"]] + rivals,
                "text": f"A significant gap ({stat}); {best['effect']} and {', '.join(rivals)} explain it "
                        f"about equally well (P(best) {best['p_best']:.2f}): these data cannot tell them apart."}
    return {"kind": "explained", "p_gap": p_gap, "effect": best["effect"], "estimate": best["estimate"],
            "ci95": best["ci95"],
            "text": f"A significant gap ({stat}), explained by {best['effect']} ({best['title'].lower()}): "
                    f"{best['parameter']} = {best['estimate']:.4g} (95 % CI {best['ci95'][0]:.4g} to "
                    f"{best['ci95'][1]:.4g}), P(best) {best['p_best']:.2f}, held-out gap reduced by "
                    f"{_pct(best['holdout_gap_reduction'])}."}


#: An estimate within this fraction of its effect's range (on the fitting scale) of a bound sits on it.
PINNED_FRACTION = 0.005


def _estimate_at_bound(eff, u: float | None) -> str | None:
    """"lower" or "upper" when the fitted parameter ``u`` (fitting scale) sits on that bound of the effect's range,
    unless the bound is the effect's off value (there the effect is simply absent, which the gap test judges)."""
    if u is None or not math.isfinite(u):
        return None
    lo, hi = float(eff.to_fit(eff.lower)), float(eff.to_fit(eff.upper))
    tol = PINNED_FRACTION * (hi - lo)
    off = None if eff.off is None else float(eff.to_fit(eff.off))
    for side, b in (("lower", lo), ("upper", hi)):
        if abs(u - b) <= tol and (off is None or abs(off - b) > tol):
            return side
    return None


def _reduction(z: np.ndarray, z_base: np.ndarray, mask: np.ndarray, systematic: bool = False) -> float:
    """1 - RMS of the standardised gaps ``z`` over ``mask`` relative to those of ``z_base``.

    ``systematic``: of their parts beyond noise.  Without a model-form gap a standardised gap has
    E z² = 1, so Σ z² - n estimates the squared systematic gap of n statistics; the reduction is
    1 - sqrt(max(Σ z² - n, 0) / (Σ z_base² - n)), NaN when the "before" is itself within noise.  The
    plain ratio expects no more than 1 - sqrt(n / Σ z_base²) even from a perfect model (four held-out
    means 3.3 SE off each: 70 %).
    """
    if not mask.any():
        return math.nan
    a, b, n = _held_sums(z, z_base, mask)
    if systematic:
        return 1.0 - math.sqrt(max(a - n, 0.0) / (b - n)) if b > n else math.nan
    return 1.0 - math.sqrt(a / b) if b > 0 else math.nan


def _past_noise(z: np.ndarray, z_base: np.ndarray, mask: np.ndarray) -> tuple[dict, np.ndarray]:
    """The held-out reductions that look past the noise, of ``z`` against ``z_base`` over ``mask``: of the
    systematic part (with its one-sided 95 % lower bound) and where the gap is located; and that location."""
    where = _located(z, z_base, mask)
    return ({"holdout_gap_reduction_systematic": _reduction(z, z_base, mask, True),
             "holdout_gap_reduction_systematic_lower95": _systematic_lower(z, z_base, mask),
             "holdout_gap_reduction_located": _reduction(z, z_base, where)}, where)


def _located(z: np.ndarray, z_base: np.ndarray, mask: np.ndarray, level: float = 0.05) -> np.ndarray:
    """The statistics of ``mask`` where a gap is located: |z| beyond the two-sided ``level`` bound,
    Bonferroni over the statistics of ``mask`` (2.50 for four), before (``z_base``) or after (``z``).

    :func:`_reduction` over them is the held-out gap's reduction where the gap budget puts it: the
    plain ratio over every held-out statistic also counts those at noise level, which no model can
    shrink.  A statistic that the candidate pushes out of the noise counts too, against it.
    """
    from scipy import stats

    n = int(np.sum(mask & np.isfinite(z_base)))
    if n == 0:
        return np.zeros_like(mask)
    zc = stats.norm.isf(level / (2 * n))
    with np.errstate(invalid="ignore"):
        return mask & ((np.abs(z_base) > zc) | (np.abs(z) > zc))


def _held_sums(z: np.ndarray, z_base: np.ndarray, mask: np.ndarray) -> tuple[float, float, float]:
    # Σ z², Σ z_base² over mask and the number of statistics in it
    return (float(np.nansum(z[mask] ** 2)), float(np.nansum(z_base[mask] ** 2)),
            float(np.sum(np.isfinite(z_base[mask]))))


def _systematic_lower(z: np.ndarray, z_base: np.ndarray, mask: np.ndarray, q: float = 0.95) -> float:
    """One-sided ``q`` lower bound of the systematic reduction: the "after" excess at its upper bound λ, where
    P(noncentral χ²_n(λ) ≤ Σ z²) = 1 - q; the "before" excess Σ z_base² - n as estimated (it is the large one)."""
    from scipy import optimize, stats

    if not mask.any():
        return math.nan
    a, b, n = _held_sums(z, z_base, mask)
    if not b > n:
        return math.nan
    if stats.chi2.cdf(a, n) <= 1.0 - q:
        lam = 0.0
    else:
        hi = max(4.0 * a, 10.0)
        lam = optimize.brentq(lambda x: stats.ncx2.cdf(a, n, x) - (1.0 - q), 1e-9, hi)
    return 1.0 - math.sqrt(lam / (b - n))


def _g(v: Any) -> str:
    """A scene option's value for a test's title."""
    return f"{v:g}" if isinstance(v, float) else str(v)


def _menu_repeats(study: Study, menu: Sequence[Observation]) -> list[int]:
    """Simulated repeats of one model for each test of the extra-test menu (its own, or the study's)."""
    return [study.repeats if o.repeats is None else o.repeats for o in menu]


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %" if math.isfinite(x) else "n/a (no held-out observation)"


def _simulated_reduction(v: dict, base: dict | None, hold: np.ndarray, systematic: bool = False) -> float:
    """:func:`_reduction` of the held-out standardised gaps simulated at the candidate's fit against ``base``'s."""
    return math.nan if base is None else _reduction(v["z_after"], base["z_after"], hold, systematic)


def _after_rows(defs, y, v) -> list[dict]:
    rows = []
    for k, d in enumerate(defs):
        rows.append({"statistic": d.label, "role": d.role, "measured": float(y[k]), "simulated": float(v["stats"][k]),
                     "gap": float(v["stats"][k] - y[k]),
                     "gap_pct": float(100 * (v["stats"][k] - y[k]) / abs(y[k])) if y[k] != 0 else math.nan,
                     "z": float(-v["z_after"][k]), "surrogate_z": float(v["surrogate_z"][k])})
    return rows


def _gap_budget(study, defs, y, sig, y0, se0, base_fit, fits, verified, measured, base_per, res, rng,
                parts: dict | None = None) -> list[dict]:
    rows = []
    total = float(np.nansum([((y0[k] - y[k]) ** 2 / (sig[k] ** 2 + se0[k] ** 2)) for k in range(len(defs))]))
    for k, d in enumerate(defs):
        o = next(o for o in study.observations if o.name == d.obs)
        gap = float(y0[k] - y[k])
        comb = math.sqrt(sig[k] ** 2 + se0[k] ** 2)
        row = {"statistic": d.label, "observation": d.obs, "kind": d.kind, "role": d.role, "unit": d.unit,
               "scene": o.scene, "observable": o.observable,
               "measured": float(y[k]), "measured_se": float(sig[k]),
               "measured_ci95": [float(y[k] - 1.96 * sig[k]), float(y[k] + 1.96 * sig[k])],
               "simulated": float(y0[k]), "simulated_se": float(se0[k]),
               "simulated_ci95": [float(y0[k] - 1.96 * se0[k]), float(y0[k] + 1.96 * se0[k])],
               "gap": gap, "gap_pct": float(100 * gap / abs(y[k])) if y[k] != 0 else math.nan,
               "z": gap / comb if comb > 0 else math.inf, "z_measured": gap / sig[k] if sig[k] > 0 else math.inf,
               "share": (gap ** 2 / comb ** 2) / total if total > 0 and comb > 0 else math.nan,
               "noise": {"measurement_se": float(sig[k]), "simulation_se": float(se0[k])},
               "after_refit_z": float(-base_fit.z[k]), "after_refit_surrogate_z": float(-base_fit.z[k]),
               "after_refit_simulated": False}
        if "baseline_refit" in verified:
            row["noise"]["surrogate_error_z"] = float(verified["baseline_refit"]["surrogate_z"][k])
            # the re-fitted baseline as simulated at its fit: the linear surrogate of the twin of a slow lift
            # said the re-fitted frictions closed the 45 mm pile (z -1.8); simulated there it stayed at -10
            row["after_refit_z"] = float(-verified["baseline_refit"]["z_after"][k])
            row["after_refit_simulated"] = True
        if d.location and o.measured.values is not None:
            row["distribution"] = A.localise(o.measured.values, res[("baseline", o.name)], rng)
        if d.location and o.measured.parts:
            row["parts"] = within_test(o, (parts or {}).get(("baseline", o.name), {}))
        rows.append(row)
    return rows


def within_test(o: Observation, simulated: dict[str, np.ndarray]) -> list[dict]:
    """The gap of each part of one test (a pile's flanks, the halves of its band): measured and simulated mean,
    their SEs, the gap and its z (the parts localise; they do not enter the fit)."""
    from gingercal.scenes.runner import get_scene

    labels = getattr(get_scene(o.scene)[0], "PARTS", {})
    rows = []
    for k, m in o.measured.parts.items():
        s = simulated.get(k)
        if s is None:
            continue
        s = s[np.isfinite(s)]
        if m.size < 2 or s.size < 2:
            continue
        sm, ss = float(m.std(ddof=1) / math.sqrt(m.size)), float(s.std(ddof=1) / math.sqrt(s.size))
        gap = float(s.mean() - m.mean())
        comb = math.hypot(sm, ss)
        rows.append({"part": labels.get(k, k), "observable": k, "measured": float(m.mean()), "measured_se": sm,
                     "n_measured": int(m.size), "simulated": float(s.mean()), "simulated_se": ss,
                     "n_simulated": int(s.size), "gap": gap, "z": gap / comb if comb > 0 else math.inf})
    return rows


#: Simulated SE over measured SE beyond which a location statistic's gap is limited by simulation noise.
NOISE_LIMITED_RATIO = 2.0


def _noise_limited(budget_rows: list[dict], study, ratio: float = NOISE_LIMITED_RATIO) -> list[dict]:
    """The location statistics whose simulated standard error exceeds ``ratio`` × the measured one, with the
    repeats that would bring it level (SE falls as 1/√n): n × (SE_sim / SE_meas)², rounded up to a multiple of 10."""
    reps = dict(zip((o.name for o in study.observations), study.observation_repeats))
    out = []
    for r in budget_rows:
        se_m, se_s = r["measured_se"], r["simulated_se"]
        if r["kind"] == "sd" or not (se_m > 0 and math.isfinite(se_s)) or se_s <= ratio * se_m:
            continue
        n = int(reps[r["observation"]])
        out.append({"statistic": r["statistic"], "observation": r["observation"], "se_ratio": se_s / se_m,
                    "repeats": n, "repeats_to_match": int(10 * math.ceil(n * (se_s / se_m) ** 2 / 10))})
    return out


#: Separation of the two leading explanations, in standard errors, that a discriminating test should reach.
DECISIVE_Z = 3.0


def separation(a: dict, b: dict, se_bench: float, n_bench: int, stat: str) -> tuple[float, float]:
    """How far a bench test would set two explanations apart on statistic ``stat`` ("mean" or "sd"), and the
    repeats (bench and each simulation alike) at which that reaches :data:`DECISIVE_Z` standard errors.

    ``a``, ``b``: :func:`repeat_stats` of the test simulated under each explanation (their ``n`` repeats);
    ``se_bench``: the standard error of the statistic on a bench of ``n_bench`` repeats.  The separation is
    |a − b| / √(SE_a² + SE_b² + SE_bench²); each squared SE scales as 1/n, so the repeats for a decisive
    separation are Z² Σ SE_i² n_i / (a − b)² (infinite where the two agree)."""
    key, se_key = ("mean", "se_mean") if stat == "mean" else ("sd", "se_sd")
    d = abs(float(a[key]) - float(b[key]))
    terms = [(float(np.nan_to_num(a[se_key])), a["n"]), (float(np.nan_to_num(b[se_key])), b["n"]), (se_bench, n_bench)]
    den = math.sqrt(sum(se ** 2 for se, _ in terms))
    if not (den > 0 and math.isfinite(d)):
        return math.nan, math.nan
    need = DECISIVE_Z ** 2 * sum(se ** 2 * n for se, n in terms) / d ** 2 if d > 0 else math.inf
    return d / den, need


def _bench_se(a: dict, b: dict, n_bench: int) -> dict[str, float]:
    """Standard errors of a bench's mean and SD over ``n_bench`` repeats of a test whose repeats scatter like
    the two explanations' (``repeat_stats`` of each): SD/√n for the mean; for the SD the simulations' own
    bootstrap SE per √repeat, relative to their SD (heavy tails make it larger than the normal SD/√(2(n − 1)))."""
    sd = math.sqrt(0.5 * (np.nan_to_num(a["sd"]) ** 2 + np.nan_to_num(b["sd"]) ** 2))
    rel = [r["se_sd"] * math.sqrt(r["n"]) / r["sd"] for r in (a, b) if r["sd"] > 0 and math.isfinite(r["se_sd"])]
    rel_sd = math.sqrt(np.mean(np.square(rel))) if rel else 1.0 / math.sqrt(2.0)
    return {"mean": sd / math.sqrt(n_bench), "sd": sd * rel_sd / math.sqrt(n_bench)}


def _discriminate(study, spec, cache, menu, pair, ranking, base_fit, theta, names, ev, rng) -> list[dict]:
    by = {r["effect"]: r for r in ranking}

    def pt(e):
        if e == "baseline":
            return Point("disc_baseline", None, None, tuple(sorted((n, float(theta[n] + d))
                                                                  for n, d in zip(names, base_fit.dtheta))))
        r = by[e]
        return Point(f"disc_{e}", e, r["estimate"], tuple(sorted(r["refit"].items())))

    ev2 = Evaluator(spec, menu, _menu_repeats(study, menu), study.seed, cache, **ev.batch_opts)
    res = ev2.run([pt(pair[0]), pt(pair[1])])
    ev.simulations += ev2.simulations
    ev.reused += ev2.reused
    rows = []
    for o in menu:
        a = A.repeat_stats(res[(pt(pair[0]).label, o.name)], rng)
        b = A.repeat_stats(res[(pt(pair[1]).label, o.name)], rng)
        # the bench: as many repeats as the study's test of this scene, its spread that of the two explanations
        n_bench = max(int(o.measured.n), 3)
        se = _bench_se(a, b, n_bench)
        sep = {s: separation(a, b, se[s], n_bench, s) for s in ("mean", "sd")}
        best = max(sep, key=lambda s: sep[s][0] if math.isfinite(sep[s][0]) else -1.0)
        need = sep[best][1]
        rows.append({"test": o.note, "scene": o.scene, "options": o.options, "observable": o.observable,
                     pair[0]: a["mean"], pair[1]: b["mean"], f"{pair[0]}_sd": a["sd"], f"{pair[1]}_sd": b["sd"],
                     "separation_z": sep[best][0], "statistic": best, "separation_mean_z": sep["mean"][0],
                     "separation_sd_z": sep["sd"][0], "bench_repeats": n_bench,
                     # at least 3: fewer repeats give no spread, and no mean worth a bench's word
                     "repeats_for_decisive": max(3, int(math.ceil(need))) if math.isfinite(need) else None})
    rows.sort(key=lambda r: -(r["separation_z"] if math.isfinite(r["separation_z"]) else -1))
    return rows


def _deciding_line(discrimination: list[dict], plan: Plan, options: "DiagnoseOptions", menu_size: int) -> str:
    """What the diagnosis can say about the test that would tell the leading explanations apart."""
    if discrimination:
        t = discrimination[0]
        what = "mean" if t["statistic"] == "mean" else "spread (SD)"
        if t["separation_z"] >= DECISIVE_Z:
            return (f"The leading explanations fit these data equally well; run the discriminating test named below: "
                    f"{t['test']} sets them {t['separation_z']:.2g} SE apart on its {what} at {t['bench_repeats']} "
                    "bench repeats.")
        n = t["repeats_for_decisive"]
        return (f"The leading explanations fit these data equally well, and no extra test of the menu tells them apart "
                f"at the bench's size: the best, {t['test']}, sets them {t['separation_z']:.2g} SE apart on its {what} "
                f"at {t['bench_repeats']} repeats" + (f"; about {n} repeats (bench and simulation) would reach "
                                                      f"{DECISIVE_Z:g} SE." if n else ".")
                + " A test of another kind, where the two act differently, would decide sooner.")
    if not options.extra_tests:
        why = "no extra test was simulated (--no-extra-tests); run again with extra tests to find the one that decides."
    elif menu_size == 0:
        why = ("the study's scenes offer no test under other conditions that it lacks; a test of another kind, "
               "where the two act differently, would decide.")
    elif not plan.extra_tests:
        why = "the budget left out the extra tests; raise --budget to find the one that decides."
    else:
        why = "no extra test was simulated."
    return "The leading explanations fit these data equally well; " + why


def _conclusions(study, defs, cal, names, significant, ranking, verdict, prior, deciding: str) -> list[str]:
    out = []
    n_cal = int(cal.sum())
    n_hold = len(defs) - n_cal
    if n_cal <= len(names):
        src = "; ".join(f"{n} SD {prior[n][0]:.3g} ({prior[n][1]})" for n in names)
        out.append(f"Only {n_cal} calibration statistic(s) for {len(names)} re-fitted parameter(s): the re-fit is held "
                   f"by its prior ({src}); an effect's parameter cannot be fitted independently of the calibrated "
                   "ones.")
    if n_hold == 0:
        out.append("No held-out observation: no prediction is tested; every score rests on the calibration fit "
                   "alone. Add a test at other conditions (see the discriminating tests) with role = \"holdout\".")
    small = [o.name for o in study.observations if o.measured.n < 10]
    if small:
        out.append(f"Observations with fewer than 10 measured repeats ({', '.join(small)}): their spread is "
                   "known only roughly.")
    summ = [o.name for o in study.observations if o.measured.values is None]
    if summ:
        out.append(f"Observations given only as mean, SD and n ({', '.join(summ)}): their distributions cannot be "
                   "compared quantile by quantile.")
    if significant and ranking and math.isfinite(ranking[0].get("holdout_gap_reduction_over_refit", math.nan)) \
            and ranking[0]["holdout_gap_reduction_over_refit"] < 0.5:
        r = ranking[0]
        out.append(f"The held-out tests do not tell {r['effect']} from a re-calibration alone: the re-fitted baseline "
                   f"predicts them about as well (held-out gap reduction over it "
                   f"{_pct(r['holdout_gap_reduction_over_refit'])}); what sets them apart is the calibration CI of "
                   "the re-fitted parameters, which the re-calibration would have to leave. A held-out test that "
                   "the effect moves and the re-fitted parameters do not would decide.")
    if verdict["kind"] == "ambiguous":
        out.append(deciding)
    if verdict.get("pinned"):
        out.append(f"{verdict['best_tried']} closes the gap only at the {verdict['pinned']} bound of its range: its "
                   "direction helps, its physics would have to be stretched past what the library allows. Before "
                   "widening that range, add a held-out test where this effect and the suspected mechanism act "
                   "differently" + (" (a rolling law: a piece rolling against a second piece, or in a rotating drum, "
                                    "where the lever arm and own against relative spin differ)."
                                    if verdict["best_tried"] == "rolling_model" else "."))
    return out


__all__ = ["DECISIVE_Z", "DEFAULT_EFFECTS", "DiagnoseOptions", "Diagnosis", "Plan", "diagnose", "extra_test_menu",
           "make_plan", "separation"]
