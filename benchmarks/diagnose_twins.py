"""Twin experiments of `gingercal diagnose`: does the diagnosis find an effect it was not told about?

For each case a synthetic bench is made from samples/diagnose/twin.toml with an effect switched on at a
hidden strength (or none: null twins over several seeds; or a mechanism outside the library), then the
diagnosis runs blind with the baseline model. All cases share one run cache: the baseline, sensitivity and
candidate simulations are the same for every twin of the template (only the bench data differ), so they run
once. Prints one row per case: the largest standardised baseline gap (gap / SE of the measured mean), the
verdict, where the withheld effect ranked, its strength estimate and 95 % CI, and the held-out gap reduction
(simulated at the fitted point; also of its systematic part, beyond the noise: docs/diagnose.md).

    .venv/bin/python benchmarks/diagnose_twins.py --out results/twins [--cases speed_restitution,none:0,...]
        [--levels 4] [--verify 3] [--repeats 8] [--workers 2] [--bench-repeats 30]

A case is EFFECT (at its strength below, twin seed 11), EFFECT=STRENGTH, none:SEED or EFFECT:SEED.

The pile effects (lift_speed, wall_friction act on repose scenes only) have a template of their own:

    .venv/bin/python benchmarks/diagnose_twins.py --template samples/diagnose/twin_pile.toml --out results/ptwins \
        --cases lift_speed=0.1,none:0,none:1 --verify 3 --workers 2

Acceptance of issue 8: six effects ranked first in >= 5, held-out gap -70 % or more, strength inside the CI;
null twins "no significant gap" in >= 4 of 5 seeds; the out-of-library twin not confidently misattributed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gingercal.diagnose.run import DiagnoseOptions, diagnose  # noqa: E402
from gingercal.diagnose.twin import make_twin  # noqa: E402

#: effect -> hidden strength, each chosen to move some observed mean by >= 3 SE of the bench mean (30 repeats) against
#: the baseline with common random numbers (the sensitivity check of docs/diagnose.md, "Twin strengths"):
#: resolution 40 and rolling_model 0.30 moved no mean by more than 1.7 and 2.7 SE, so the bench piece is made
#: bumpier than the model (an 8-sphere fill, drop_900 +17 SE; at 12 spheres, +5 SE on the bench, the re-fitted
#: baseline absorbed the gap) and the rolling spring-dashpot nearly undamped (0.1; roll_45_downhill +6.6 SE at 0.05);
#: population 0.2 (each dimension's SD 20 %, the lab's pieces 15-18 %): drop_900 +14, drop_150 +7 SE with twin
#: seed 0 (the lying drops are heavy-tailed: the seed-11 case's bench gave a largest z of 4.1); cohesion 2e4 Pa
#: (at 1e4 Pa the across tilt, its one held-out signal, sat 3.6 SE off: a perfect fit's plain held-out reduction
#: is then expected at no more than 1 - sqrt(4 / 17) = 51 %, docs/diagnose.md "Why the plain reduction stops short")
STRENGTHS = {
    "population": 0.20,
    "resolution": 8.0,
    "speed_restitution": 0.15,
    "rolling_model": 0.10,
    "anisotropic_friction": 1.3,
    "cohesion": 2.0e4,
}
DEFAULT_CASES = [*STRENGTHS, "population=0.3", "cohesion=10000", "none:0", "none:1", "none:2", "none:3", "none:4",
                 "rolling_convention", "no_tension"]


def run_case(case: str, out: Path, cache: Path, template: Path, opts: DiagnoseOptions, workers,
             bench_repeats: int = 30) -> dict:
    spec, _, seed = case.partition(":")
    seed = int(seed or 11)
    name, _, value = spec.partition("=")
    strength = float(value) if value else STRENGTHS.get(name)
    folder = out / case.replace(":", "_seed").replace("=", "_")
    t0 = time.perf_counter()
    tw = make_twin(template, folder, name, strength, seed=seed, repeats=bench_repeats, cache=cache, workers=workers)
    t1 = time.perf_counter()
    d = diagnose(tw["study"], folder / "diagnosis", opts, cache=cache, workers=workers)
    t2 = time.perf_counter()
    doc = d.doc
    zmax = max(abs(r["z_measured"]) for r in doc["gap_budget"] if r["kind"] != "sd")
    ranks = [r["effect"] for r in doc["ranking"]]
    row = {"case": case, "effect": name, "strength": strength, "max_z_measured": zmax,
           "verdict": doc["verdict"]["kind"], "pinned": doc["verdict"].get("pinned"), "p_gap": doc["gap_test"]["p"], "p_lrt": doc["gap_test"]["p_lrt"],
           "p_fit": doc["gap_test"]["p_fit"], "lrt_best": doc["gap_test"]["best"], "top": ranks[0] if ranks else None, "rank": None,
           "estimate": None, "ci95": None, "inside": None, "reduction_pred": None, "reduction_sim": None, "reduction_over_refit": None,
           "reduction_systematic": None, "reduction_systematic_lower95": None, "reduction_located": None,
           "located": None, "p_best": None, "twin_s": t1 - t0, "diagnose_s": t2 - t1,
           "simulations": doc["cost"]["simulations_run"], "reused": doc["cost"]["simulations_reused"]}
    if name in ranks:
        r = doc["ranking"][ranks.index(name)]
        row.update(rank=ranks.index(name) + 1, estimate=r["estimate"], ci95=r["ci95"],
                   inside=bool(r["ci95"][0] <= strength <= r["ci95"][1]), reduction_pred=r["holdout_gap_reduction_predicted"],
                   p_best=r["p_best"])
        v = doc["verification"].get(name)
        if v is not None:
            row["reduction_sim"] = v["holdout_gap_reduction"]
        row["reduction_over_refit"] = r.get("holdout_gap_reduction_over_refit")
        row["reduction_systematic"] = r.get("holdout_gap_reduction_systematic")
        row["reduction_systematic_lower95"] = r.get("holdout_gap_reduction_systematic_lower95")
        row["reduction_located"] = r.get("holdout_gap_reduction_located")
        row["located"] = r.get("holdout_gap_located")
    return row


def fmt(x, d=3):
    if x is None:
        return "-"
    if isinstance(x, float):
        return "nan" if not math.isfinite(x) else f"{x:.{d}g}"
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(fmt(v, d) for v in x) + "]"
    return str(x)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "twins")
    ap.add_argument("--template", type=Path, default=ROOT / "samples" / "diagnose" / "twin.toml")
    ap.add_argument("--cases", default=",".join(DEFAULT_CASES))
    ap.add_argument("--levels", type=int, default=4)
    ap.add_argument("--bootstrap", type=int, default=200)
    ap.add_argument("--verify", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=None,
                    help="the template's simulation.repeats (observations with repeats of their own keep them)")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--bench-repeats", type=int, default=30,
                    help="repeats of every twin bench test (the lab's 30; more: a sharper bench, a smaller measured SE)")
    a = ap.parse_args()
    cache = a.out / "cache"
    opts = DiagnoseOptions(levels=a.levels, bootstrap=a.bootstrap, verify=a.verify, extra_tests=False)
    template = a.template
    if a.repeats is not None:  # a copy of the template with another number of simulated repeats
        import dataclasses

        from gingercal.diagnose.study import read_study, write_study

        t = read_study(template)
        template = write_study(a.out / "template.toml", dataclasses.replace(t, repeats=a.repeats))
    rows = []
    for case in a.cases.split(","):
        row = run_case(case.strip(), a.out, cache, template, opts, a.workers, a.bench_repeats)
        rows.append(row)
        print(json.dumps(row), flush=True)
    cols = ["case", "strength", "max_z_measured", "p_gap", "verdict", "pinned", "top", "rank", "estimate", "ci95", "inside",
            "reduction_pred", "reduction_sim", "reduction_systematic", "reduction_systematic_lower95", "reduction_located", "located", "reduction_over_refit", "p_best", "twin_s", "diagnose_s", "simulations", "reused"]
    print()
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(fmt(r[c]) for c in cols) + " |")
    (a.out / "twins.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
