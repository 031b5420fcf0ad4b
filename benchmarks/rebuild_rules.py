"""How many neighbour-list rebuilds an S2 run needs under the engine's trigger and under local triggers, replayed.

The global pair bound says two spheres may have approached by more than the skin since the last build, bounded over
all spheres at once (twice the largest displacement, or the diagonal of the box of every displacement vector:
``integrate.needs_rebuild``). A local trigger bounds the approach region by region instead; since session 30 the
engine itself asks its local rule (``integrate.local_pair_spans``, rule ``cells:2:1`` here) when the global bound
fires, so the engine's rebuilds printed below are that rule's (plus the walls'). The list is a
superset of the contacts whichever rule decides when it is rebuilt, so the trajectory does not depend on the rule:
this script runs S2 once (as benchmarks/peers.py sets it up, one step a call), and after every step evaluates each
rule on the spheres' positions, each rule keeping its own build positions and counting its own rebuilds. Printed per
phase of the schedule (settling, the lift, the settling after it): the engine's rebuilds (and how many of them the
pair bound asked for; the rest are the walls'), each rule's rebuilds, and how many times the rule's local check ran
(only when the global bound fires). The replay is not timed (see benchmarks/step_profile.py for what a rebuild
costs); before it, ``--times`` runs the schedule once as benchmarks/peers.py does (one call a phase) and prints each
phase's stepping time, rebuilds and near lists.

Rules (r the radius of S2's spheres, h = 2 r + skin the engine's cell):

- ``global``: the engine's pair bound (the walls' part is not replayed);
- ``cells:F:K``: displacement boxes of cells of edge F h on the build's positions; rebuild when the union of the boxes
  of two cells at most K cells apart (each axis) is wider than the skin (its diagonal), or when the global bound
  exceeds the gap K F h - 2 r that spheres of cells farther apart had at the build;
- ``cellunion:F:K``: the same with the union of each cell's whole (2K + 1)^3 neighbourhood (a cheaper, coarser test);
- ``blocks:B``: boxes of B consecutive spheres in the engine's (spatial) order, with the pairs of blocks whose build
  boxes came within 2 r + 3 skin of each other, and the global bound against 2 skin for the rest.

Run:  .venv/bin/python benchmarks/rebuild_rules.py [--n 8000] [--rules global cells:2:1 cells:1:2 blocks:64]
      [--times] [--json PATH]     (N = 8000 with those four rules: ~15 min here)
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.ndimage import maximum_filter, minimum_filter

sys.path.insert(0, str(Path(__file__).resolve().parent))

import peers  # noqa: E402  (the scenes, as benchmarks/peers.py sets them up)

from gingercal.dem.settings import SORT_INTERVAL  # noqa: E402

P = peers.P


def _bound2(dd: np.ndarray) -> float:
    # the engine's squared bound of the approach of two spheres with displacements dd since the build
    best = float((dd * dd).sum(1).max())
    e = dd.max(0) - dd.min(0)
    return min(4.0 * best, float((e * e).sum()))


def _cell_boxes(dd: np.ndarray, idx: tuple, dims) -> tuple[np.ndarray, np.ndarray]:
    lo = np.full((*dims, 3), np.inf)
    hi = np.full((*dims, 3), -np.inf)
    for k in range(3):
        np.minimum.at(lo[..., k], idx, dd[:, k])
        np.maximum.at(hi[..., k], idx, dd[:, k])
    return lo, hi


class Rule:
    """One trigger, with its own build positions and counts."""

    def __init__(self, spec: str, x: np.ndarray, r: float, skin: float):
        self.spec = spec
        kind, *args = spec.split(":")
        self.kind = kind
        self.r, self.skin = r, skin
        self.h = 2 * r + skin
        if kind in ("cells", "cellunion"):
            self.f, self.k = float(args[0]), int(args[1])
        elif kind == "blocks":
            self.b = int(args[0])
        elif kind != "global":
            raise SystemExit(f"rebuild_rules: unknown rule {spec!r} (global, cells:F:K, cellunion:F:K, blocks:B)")
        self.rebuilds = 0
        self.checks = 0
        self.build(x)

    def build(self, x: np.ndarray) -> None:
        self.xb = x.copy()
        if self.kind in ("cells", "cellunion"):
            c = np.floor(x / (self.f * self.h)).astype(np.int64)
            c = c - c.min(0) + self.k
            self.dims = tuple(c.max(0) + self.k + 1)
            self.idx = tuple(c.T)
            self.far = self.k * self.f * self.h - 2 * self.r
        elif self.kind == "blocks":
            m = x.shape[0]
            self.nb = -(-m // self.b)
            self.pad = self.nb * self.b - m
            xp = np.concatenate([x, np.repeat(x[-1:], self.pad, 0)]).reshape(self.nb, self.b, 3)
            lo, hi = xp.min(1), xp.max(1)
            gap = np.maximum(0.0, np.maximum(lo[:, None, :] - hi[None, :, :], lo[None, :, :] - hi[:, None, :]))
            near = np.sqrt((gap * gap).sum(-1)) < 2 * self.r + 3 * self.skin
            self.pa, self.pb = np.nonzero(np.triu(near))
            self.far = 2 * self.skin

    def _local2(self, dd: np.ndarray) -> float:
        # the squared local bound of the approach
        if self.kind == "blocks":
            dp = np.concatenate([dd, np.repeat(dd[-1:], self.pad, 0)]).reshape(self.nb, self.b, 3)
            lo, hi = dp.min(1), dp.max(1)
            ext = np.maximum(hi[self.pa], hi[self.pb]) - np.minimum(lo[self.pa], lo[self.pb])
            return float((ext * ext).sum(1).max())
        lo, hi = _cell_boxes(dd, self.idx, self.dims)
        k = self.k
        if self.kind == "cellunion":
            w = 2 * k + 1
            lo_n = np.stack([minimum_filter(lo[..., a], size=w, mode="constant", cval=np.inf) for a in range(3)], -1)
            hi_n = np.stack([maximum_filter(hi[..., a], size=w, mode="constant", cval=-np.inf) for a in range(3)], -1)
            ext = hi_n[self.idx] - lo_n[self.idx]
            return float((ext * ext).sum(1).max())
        best = 0.0
        d = self.dims
        inner = tuple(slice(k, d[a] - k) for a in range(3))
        for off in itertools.product(range(0, k + 1), range(-k, k + 1), range(-k, k + 1)):
            if off[0] == 0 and (off[1] < 0 or (off[1] == 0 and off[2] < 0)):
                continue  # each pair of cells once
            other = tuple(slice(k + off[a], d[a] - k + off[a]) for a in range(3))
            with np.errstate(invalid="ignore"):
                ext = np.maximum(hi[inner], hi[other]) - np.minimum(lo[inner], lo[other])
            ext = np.where(np.isfinite(ext), ext, 0.0)  # a pair with an empty cell
            best = max(best, float((ext * ext).sum(-1).max()))
        return best

    def step(self, x: np.ndarray) -> None:
        dd = x - self.xb
        g = _bound2(dd)
        fire = g > self.skin * self.skin
        if fire and self.kind != "global":
            self.checks += 1
            fire = g > self.far * self.far or self._local2(dd) > self.skin * self.skin
        if fire:
            self.rebuilds += 1
            self.build(x)


def phase_times(n: int, seed: int, rolling: str) -> list[dict]:
    """The S2 schedule in its three calls, as benchmarks/peers.py times it: each phase's steps, time, rebuilds and
    near lists."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        sim, meta, _ = peers.s2_simulation(n, seed, rolling, Path(tmp))
        sim.run(1)
        calls = peers.s2_schedule(sim, meta)
        for name in ("settle", "lift", "after"):
            r0, nl0, s0 = sim.rebuilds, sim.near_lists, sim.step
            t0 = time.perf_counter()
            next(calls)
            t = time.perf_counter() - t0
            steps = sim.step - s0
            rows.append({"phase": name, "steps": steps, "stepping_s": t, "us_per_step": t / steps * 1e6,
                         "rebuilds": sim.rebuilds - r0, "near_lists": sim.near_lists - nl0})
            print(f"{name:7s} {steps:6d} steps in {t:6.2f} s ({t / steps * 1e6:6.1f} us a step): "
                  f"{sim.rebuilds - r0} rebuilds (one every {steps / max(1, sim.rebuilds - r0):.1f} steps), "
                  f"{sim.near_lists - nl0} near lists", flush=True)
    total = sum(r["stepping_s"] for r in rows)
    print(f"whole run {total:.2f} s, {total / (sum(r['steps'] for r in rows) * n):.3e} s per sphere-step")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=8000, help="S2 spheres")
    ap.add_argument("--seed", type=int, default=12345, help="S2 packing seed")
    ap.add_argument("--rolling", default="cdt_liggghts")
    ap.add_argument("--rules", nargs="+", default=["global", "cells:2:1", "cells:1:2", "blocks:64"])
    ap.add_argument("--times", action="store_true", help="first time the schedule's phases (one call each)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    out: dict = {"n": args.n, "seed": args.seed, "phases": []}
    if args.times:
        out["phase_times"] = phase_times(args.n, args.seed, args.rolling)
    with tempfile.TemporaryDirectory() as tmp:
        sim, meta, _ = peers.s2_simulation(args.n, args.seed, args.rolling, Path(tmp))
        sim.run(1)
        skin = sim.skin
        rules = [Rule(s, sim.a["sx"], P.R, skin) for s in args.rules]
        print(f"S2 N={args.n} seed {args.seed}: skin {skin * 1e3:g} mm; rules {' '.join(args.rules)}")
        rows: dict[str, dict] = {}
        moved = False
        xb = sim.a["sx_build"].copy()
        before = sim.rebuilds
        # the schedule one step a call; its phase from the walls' motion (the cylinder moves during the lift only)
        for _ in peers.s2_schedule(sim, meta, chunk=1):
            moving = bool(np.any(sim.a["body_vel"] != 0.0))
            moved |= moving
            name = "lift" if moving else ("after" if moved else "settle")
            row = rows.setdefault(name, {"phase": name, "steps": 0, "engine_rebuilds": 0, "engine_pair_rule": 0,
                                         "rules": {q.spec: {"rebuilds": 0, "local_checks": 0} for q in rules}})
            x = sim.a["sx"]
            row["steps"] += 1
            if sim.rebuilds > before:
                row["engine_rebuilds"] += sim.rebuilds - before
                row["engine_pair_rule"] += _bound2(x - xb) > skin * skin
            for q in rules:
                r0, c0 = q.rebuilds, q.checks
                if sim.step % SORT_INTERVAL == 0:
                    q.build(x)  # the engine renumbered and rebuilt: so does every rule (not counted)
                else:
                    q.step(x)
                row["rules"][q.spec]["rebuilds"] += q.rebuilds - r0
                row["rules"][q.spec]["local_checks"] += q.checks - c0
            xb = sim.a["sx_build"].copy()
            before = sim.rebuilds
        for row in rows.values():
            out["phases"].append(row)
            print(f"{row['phase']:7s} {row['steps']:6d} steps: engine {row['engine_rebuilds']} rebuilds "
                  f"({row['engine_pair_rule']} by the pair bound); "
                  + ", ".join(f"{k} {v['rebuilds']} ({v['local_checks']} checks)" for k, v in row["rules"].items()))
    tot = {q.spec: q.rebuilds for q in rules}
    print("whole run: " + ", ".join(f"{k} {v}" for k, v in tot.items()))
    out["total"] = tot
    if args.json:
        out["provenance"] = peers.provenance_record("benchmarks/rebuild_rules.py", args)
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
