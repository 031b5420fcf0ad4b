"""Where a step's time goes, measured inside the compiled stepping loop (S2 or S3 as benchmarks/peers.py sets them up).

A copy of ``stepper.run_steps`` is compiled with the CPU's cycle counter (LLVM's ``readcyclecounter``) read between
its parts: the integrator and the walls' motion, the rebuild check and the rebuilds, the pair forces, and the
per-sphere completion with the wall contacts and the half kick. The parts run as in a real run (each kernel finds
the data where the one before left it), which timing one kernel on a frozen state does not reproduce: on two
threads it also moves the state between the cores' caches. The cycles are shared out over the wall time of the
run; the copy adds two counter reads a part a step (~0.1 µs). ``--rebuild`` does the same for the parts of one
rebuild (``stepper.rebuild``), forced at every step. With walls at rest, the single spheres' completion also does the
next step's kick, drift and placement and its share of the rebuild check (stepper.run_steps fuses them): their time
is then in the completion's part ("+ fused"), and the first part is the walls' motion alone.

Run:  .venv/bin/python benchmarks/step_profile.py [--scene s2] [--n 2000] [--at 12000] [--steps 3000] [--serial]
      [--rebuild] [--schedule] [--json PATH]

S2 is run from the shared packing to step ``--at`` or a little past it (the schedule's calls end where its phases
do; 12 000 of its 18 467 steps: a settled pile) and then profiled for ``--steps`` steps without the schedule: the walls
go on as they were (from a step before the lift, the cylinder is never lifted). ``--schedule`` profiles the whole S2
run instead, as benchmarks/peers.py times it (settling, the lift, the collapse and the settling after it, in calls of
1000 steps; ``--at`` and ``--steps`` are then not used). S3 from its start.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import re
import sys
import tempfile
import time
from pathlib import Path

import llvmlite.ir as lir
import numpy as np
from numba import njit, types
from numba.extending import intrinsic

sys.path.insert(0, str(Path(__file__).resolve().parent))

import peers  # noqa: E402  (the scenes, as benchmarks/peers.py sets them up)

import gingercal.dem.simulation as simulation_module  # noqa: E402
from gingercal.dem.kernels import stepper  # noqa: E402
from gingercal.numba_config import NJIT  # noqa: E402


@intrinsic
def _cycles(typingctx):
    # the CPU's cycle counter (rdtsc on x86)
    def codegen(context, builder, signature, args):
        fn = builder.module.declare_intrinsic("llvm.readcyclecounter", fnty=lir.FunctionType(lir.IntType(64), []))
        return builder.call(fn, [])

    return types.int64(), codegen


STEP_PARTS = ("kick, drift, placement; walls move", "rebuild check and rebuilds", "near list check and near lists",
              "pair forces", "completion, walls, half kick (+ fused)")
# the statements of run_steps' step loop that open each part after the first (source text, exact); the counter is
# read at each one's indentation (the near list's part is the spheres' path's alone: zero on the general path)
_STEP_MARKS = ("        wdisp = wall_displacement(", "        if sphere_pairs:\n", "            pair_forces_spheres(",
               "        if plain:\n", "        if prime:\n            break")


def _timed_run_steps(serial: bool):
    """run_steps (or its serial clone) with the part counters: one more argument, ``tt`` (len(STEP_PARTS)) int64."""
    kernel = stepper.run_steps_serial if serial else stepper.run_steps
    src = inspect.getsource(stepper.run_steps.py_func).replace("@njit(**NJIT)\n", "", 1)
    src, n = re.subn(r"rolling_hist, info\):", "rolling_hist, info, tt):", src, count=1)
    head = "    for k in range(nsteps):\n"
    if n != 1 or head not in src:
        raise SystemExit("step_profile: run_steps' source no longer has the expected shape; update _STEP_MARKS")
    src = src.replace(head, head + "        _t = _cycles()\n", 1)
    for part, mark in enumerate(_STEP_MARKS):
        if mark not in src:
            raise SystemExit(f"step_profile: run_steps no longer contains {mark.strip()!r}; update _STEP_MARKS")
        pad = " " * (len(mark) - len(mark.lstrip()))
        src = src.replace(mark, f"{pad}tt[{part}] += _cycles() - _t\n{pad}_t = _cycles()\n" + mark, 1)
    g = dict(kernel.py_func.__globals__)
    g["_cycles"] = _cycles
    exec(compile(src, "run_steps_profiled", "exec"), g)
    return njit(**dict(NJIT, cache=False))(g["run_steps"])


def _timed_rebuild(serial: bool):
    """rebuild with a counter after each of its kernel calls; returns (kernel, names of the counters)."""
    kernel = (stepper.run_steps_serial if serial else stepper.run_steps).py_func.__globals__["rebuild"]
    src = inspect.getsource(stepper.rebuild.py_func).replace("@njit(**NJIT)\n", "", 1)
    src = src.replace("rolling_hist, info):", "rolling_hist, info, tt):", 1)
    lines, out, names = src.split("\n"), [], []
    i = 0
    while i < len(lines):
        line = lines[i]
        out.append(line)
        if line.startswith("    m = sx.shape[0]"):
            out.append("    _t = _cycles()")
        call = re.match(r"\s*(?:\w+ = )?([a-z_]+)\(", line)
        if call and call.group(1) in kernel.py_func.__globals__ and call.group(1) not in ("range", "max", "min"):
            depth = line.count("(") - line.count(")")
            while depth > 0:
                i += 1
                out.append(lines[i])
                depth += lines[i].count("(") - lines[i].count(")")
            pad = " " * (len(line) - len(line.lstrip()))
            out += [f"{pad}tt[{len(names)}] += _cycles() - _t", f"{pad}_t = _cycles()"]
            names.append(call.group(1))
        i += 1
    g = dict(kernel.py_func.__globals__)
    g["_cycles"] = _cycles
    exec(compile("\n".join(out), "rebuild_profiled", "exec"), g)
    return njit(**dict(NJIT, cache=False))(g["rebuild"]), names


def _scene(args, workdir: Path):
    if args.scene == "s3":
        sim = peers.s3_simulation(args.rolling, parallel=not args.serial)
        sim.run(1)
        return sim
    sim, meta, _ = peers.s2_simulation(args.n, args.seed, args.rolling, workdir, parallel=not args.serial)
    sim.run(1)
    done = 1
    if args.at > 1:
        for k in peers.s2_schedule(sim, meta, chunk=min(1000, args.at - 1)):
            done += k
            if done >= args.at:
                break
    return sim


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=["s2", "s3"], default="s2")
    ap.add_argument("--n", type=int, default=2000, help="S2 spheres")
    ap.add_argument("--seed", type=int, default=12345, help="S2 packing seed")
    ap.add_argument("--at", type=int, default=12000, help="S2: the step the profile starts at (12 000: settled)")
    ap.add_argument("--steps", type=int, default=3000, help="steps profiled")
    ap.add_argument("--rolling", default="cdt_liggghts")
    ap.add_argument("--serial", action="store_true", help="gingercal's serial kernels (default: parallel)")
    ap.add_argument("--rebuild", action="store_true", help="also the parts of a rebuild (200 forced rebuilds)")
    ap.add_argument("--schedule", action="store_true", help="S2: profile the whole run, lift and collapse included")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.steps < 1 or args.at < 1:
        ap.error("--steps and --at must be at least 1")
    if args.schedule and args.scene != "s2":
        ap.error("--schedule is S2's (S3 is profiled from its start anyway)")
    with tempfile.TemporaryDirectory() as tmp:
        if args.schedule:
            sim, meta, _ = peers.s2_simulation(args.n, args.seed, args.rolling, Path(tmp), parallel=not args.serial)
            where = "its start, the whole schedule"
        else:
            sim = _scene(args, Path(tmp))
            sim.settings = dataclasses.replace(sim.settings, parallel=not args.serial)
            where = f"step {sim.step}" if args.scene == "s2" else "its start"
        print(f"{args.scene.upper()} from {where}, {'serial' if args.serial else 'parallel'} kernels: compiling the "
              f"profiled copy of run_steps (not cached)", flush=True)
        tt = np.zeros(len(STEP_PARTS), dtype=np.int64)
        timed = _timed_run_steps(args.serial)
        saved = simulation_module.run_steps, simulation_module.run_steps_serial
        simulation_module.run_steps = simulation_module.run_steps_serial = lambda *a: timed(*a, tt)
        try:
            sim.run(1 if args.schedule else 20)
            tt[:] = 0
            r0, n0 = sim.rebuilds, sim.near_lists
            t0 = time.perf_counter()
            if args.schedule:
                args.steps = sum(peers.s2_schedule(sim, meta, chunk=1000))
            else:
                sim.run(args.steps)
            wall = time.perf_counter() - t0
        finally:
            simulation_module.run_steps, simulation_module.run_steps_serial = saved
        per_step = wall / args.steps
        share = tt / tt.sum()
        m = int(sim.a["sr"].shape[0])
        print(f"{m} spheres, {int(sim.a['row_start'][-1])} listed pairs, {sim.contact_count()} contacts at the end; "
              f"{sim.rebuilds - r0} rebuilds and {sim.near_lists - n0} near lists in {args.steps} steps: "
              f"{per_step * 1e6:.1f} us a step ({per_step / m:.3e} s per sphere-step)")
        rows = []
        for name, f in zip(STEP_PARTS, share):
            print(f"  {name:<40} {100 * f:5.1f} %  {per_step * f * 1e6:7.1f} us a step")
            rows.append({"part": name, "share": float(f), "us_per_step": float(per_step * f * 1e6)})
        record = {"scene": args.scene, "spheres": m, "parallel": not args.serial,
                  "start_step": 1 if args.schedule else args.at, "schedule": args.schedule, "steps": args.steps,
                  "us_per_step": per_step * 1e6, "rebuilds": sim.rebuilds - r0, "near_lists": sim.near_lists - n0,
                  "parts": rows}
        if args.rebuild:
            kernel, names = _timed_rebuild(args.serial)
            a = sim.a
            scal = {"rmax": float(a["sr"].max()), "skin": sim.skin, "rolling_hist": sim.settings.rolling_model == "epsd",
                    "info": sim._info}
            kargs = [scal[k] if k in scal else a[k] for k in inspect.signature(stepper.rebuild.py_func).parameters]
            rt = np.zeros(len(names), dtype=np.int64)
            kernel(*kargs, rt)
            rt[:] = 0
            t0 = time.perf_counter()
            for _ in range(200):
                kernel(*kargs, rt)
            one = (time.perf_counter() - t0) / 200
            print(f"one rebuild (the lists rebuilt from the same state, 200 times): {one * 1e6:.1f} us")
            parts = []
            for name, c in zip(names, rt):
                if c:
                    print(f"  {name:<40} {100 * c / rt.sum():5.1f} %  {one * 1e6 * c / rt.sum():7.1f} us")
                    parts.append({"part": name, "us": float(one * 1e6 * c / rt.sum())})
            record["rebuild"] = {"us": one * 1e6, "parts": parts}
    if args.json:
        record["provenance"] = peers.provenance_record("benchmarks/step_profile.py", args)
        args.json.write_text(json.dumps(record, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
