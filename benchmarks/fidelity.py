"""Physics fidelity of the simulated task: penetration, plain-push jams, expert success.

For each clearance x tilt range x timestep cell it runs, on the same seeded starts, plain
pushing (always action 1) and the ``ScriptedExpert``, and prints the maximum contact
penetration, push success and jam rates, expert success and insertion time (median and
p90, failures counted at the 30 s limit). A second table varies friction, the compliance
centre's height above the tip, rotational stiffness and wiggle amplitude at 6 µm and the
default tilt. Cells whose resolved task config is the same share their episodes.

    python benchmarks/fidelity.py            # full grid + sensitivity (hours on 2 cores)
    python benchmarks/fidelity.py --quick    # a few starts per cell, for development
    python benchmarks/fidelity.py --only grid --workers 16 --json outputs/fidelity.json
    python benchmarks/fidelity.py --only grid --clearances 6 --tilts 2 --rows outputs/bench/rows.jsonl
    python benchmarks/fidelity.py --only grid --clearances 6 --tilts 2 --no-half-dt --substeps   # the maximum

``--rows`` keeps every finished episode in a JSON-lines file and skips those already
there, so a long run can be interrupted and resumed, or split into subsets and merged
(rerun without the subset filters and the same ``--rows`` to print the whole table). A row
is reused only when it was simulated in this environment (the versions, code digest and CPU
of :data:`peg_torchrl.provenance.FIGURE_KEYS`); others are simulated again.

The task reads the contact penetration once per 10 ms control step, after its 80 substeps.
``--substeps`` also reads it after every substep (the deepest penetration of the episode at
any substep: slower; the figure to report as the maximum) and prints both.

Halving the timestep keeps the contact time constant (``contact.timeconst_s``) fixed, so
the dt/2 column tests the integration, not a stiffer contact.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from peg_torchrl.envs import ScriptedExpert, SimTaskConfig, load
from peg_torchrl.envs.actions import PegAction
from peg_torchrl.evaluation import wilson_interval
from peg_torchrl.provenance import describe, environment, environment_id

#: The environment this process simulates in, and its id in every row.
MEASURED_IN = environment(entries=[__file__])  # numpy and MuJoCo only: no torch threads
ENV_ID = environment_id(MEASURED_IN)

CLEARANCES_UM = (6.0, 10.0, 25.0, 50.0)
TILTS_DEG = (0.5, 1.0, 1.5, 2.0)
#: A failed episode whose tip moved less than this in its last second is a jam, mm.
JAM_PROGRESS_MM = 0.02
#: The penetration target at 6 µm (the gap is 3 µm per side): episodes above it are counted.
PENETRATION_TARGET_UM = 1.0


@dataclass(frozen=True)
class Job:
    cell: tuple
    overrides: tuple  # sorted (key, value) pairs for load()
    seed: int
    policy: str

    @property
    def episode_key(self) -> str:
        """Identity of the simulated episode: cells with the same resolved task config
        (a sensitivity value equal to the default, say) share their episodes."""
        config = dataclasses.asdict(SimTaskConfig.from_overrides(**dict(self.overrides)))
        return json.dumps([config, self.seed, self.policy], sort_keys=True)


#: ``--substeps``: read the penetration after every physics substep too (set before the pool forks).
SUBSTEPS = False


def run_job(job: Job) -> dict:
    env = load(seed=job.seed, **dict(job.overrides))
    deepest = [0.0]
    if SUBSTEPS:  # dm_control steps the physics n_sub_steps at a time: one at a time instead
        physics = env.physics
        step = physics.step

        def one_at_a_time(nstep: int = 1) -> None:
            for _ in range(nstep):
                step(1)
                deepest[0] = max(deepest[0], physics.max_penetration_um())

        physics.step = one_at_a_time
    expert = ScriptedExpert()
    ts = env.reset()
    z = [ts.observation["pose"][2]]
    pen = 0.0
    while not ts.last():
        action = PegAction.PUSH if job.policy == "push" else expert.act(ts)
        ts = env.step(action)
        z.append(ts.observation["pose"][2])
        pen = max(pen, float(ts.observation["penetration_um"][0]))
    task = env.task
    steps = len(z) - 1
    last_s = min(100, steps)
    creep_window = min(1000, steps)
    failed = not task.success
    jam = failed and (z[-1 - last_s] - z[-1]) < JAM_PROGRESS_MM
    return {
        "key": job.episode_key,
        "policy": job.policy,
        "seed": job.seed,
        "success": bool(task.success),
        "time_s": task.insertion_time_s if task.success else steps * 0.01,
        "jam": bool(jam),
        "jam_depth_mm": float(-z[-1]) if jam else None,
        "creep_um_per_s": float((z[-1 - creep_window] - z[-1]) * 1e3 / (creep_window * 0.01))
        if jam else None,
        "penetration_um": pen,
        **({"penetration_substep_um": deepest[0]} if SUBSTEPS else {}),
        "physics_error": bool(task.physics_error),
        "env": ENV_ID,
    }


def summarize(rows: list[dict]) -> dict:
    n = len(rows)
    wins = sum(r["success"] for r in rows)
    times = np.array([r["time_s"] for r in rows])
    jams = [r for r in rows if r["jam"]]
    lo, hi = wilson_interval(wins, n)
    return {
        "n": n,
        "success": wins / n,
        "success_ci95": (lo, hi),
        "jam": len(jams) / n,
        "time_median_s": float(np.median(times)),
        "time_p90_s": float(np.percentile(times, 90)),
        "penetration_max_um": max(r["penetration_um"] for r in rows),
        "penetration_substep_max_um": (max(r["penetration_substep_um"] for r in rows)
                                       if all("penetration_substep_um" in r for r in rows) else None),
        "penetration_over_target": sum(r["penetration_um"] > PENETRATION_TARGET_UM for r in rows),
        "penetration_substep_over_target": (
            sum(r["penetration_substep_um"] > PENETRATION_TARGET_UM for r in rows)
            if all("penetration_substep_um" in r for r in rows) else None),
        "physics_errors": sum(r["physics_error"] for r in rows),
        "jam_depth_mm": (float(np.min([r["jam_depth_mm"] for r in jams])),
                         float(np.max([r["jam_depth_mm"] for r in jams]))) if jams else None,
        "creep_um_per_s_median": float(np.median([r["creep_um_per_s"] for r in jams]))
        if jams else None,
    }


def grid_jobs(n_default: int, n_other: int, default_tilt: float,
              clearances=CLEARANCES_UM, tilts=TILTS_DEG, sets=None, seeds=None,
              half_dt: bool = True) -> list[Job]:
    sets = dict(sets or {})
    base = SimTaskConfig.from_overrides(**sets)
    dt = base.contact.timestep_s
    jobs = []
    for c, tilt, step in itertools.product(clearances, tilts, (dt, dt / 2) if half_dt else (dt,)):
        n = n_default if (c == 6.0 and math.isclose(tilt, default_tilt)) else n_other
        cell = ("grid", c, tilt, step)
        overrides = tuple(sorted(dict(sets, clearance_um=c, tilt_range_deg=tilt, timestep_s=step).items()))
        for seed, policy in itertools.product(seeds or range(n), ("push", "expert")):
            jobs.append(Job(cell, overrides, seed, policy))
    return jobs


SENSITIVITY = {
    "friction": (0.04, 0.06, 0.08, 0.1),
    "compliance_offset_mm": (0.0, 15.0, 30.0, 50.0),
    "rotational_stiffness_nm_per_rad": (0.5, 1.0, 2.0),
    "wiggle_torque_std_nm": (0.02, 0.04, 0.08),
}


def sensitivity_jobs(n: int, keys=tuple(SENSITIVITY), sets=None) -> list[Job]:
    jobs = []
    for key in keys:
        for value in SENSITIVITY[key]:
            cell = ("sensitivity", key, value)
            overrides = tuple(sorted(dict(sets or {}, **{key: value}).items()))
            for seed, policy in itertools.product(range(n), ("push", "expert")):
                jobs.append(Job(cell, overrides, seed, policy))
    return jobs


def cell_n(stats: dict) -> str:
    """Starts in a cell: one number, or push/expert counts when they differ (partial rows)."""
    ns = [stats[p]["n"] for p in ("push", "expert") if p in stats]
    return str(ns[0]) if len(set(ns)) == 1 and len(ns) == 2 else "/".join(
        f"{stats[p]['n'] if p in stats else 0}" for p in ("push", "expert"))


def fmt_cell(stats: dict, policy: str) -> str:
    s = stats.get(policy)
    if s is None:  # only with --no-run on a partial rows file
        return "-"
    if policy == "push":
        return f"{s['success'] * 100:5.1f} / {s['jam'] * 100:5.1f}"
    return f"{s['success'] * 100:5.1f} ({s['time_median_s']:.1f}/{s['time_p90_s']:.1f})"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="few starts per cell")
    parser.add_argument("--only", choices=("grid", "sensitivity"), default=None)
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    parser.add_argument("--starts", type=int, default=None, help="starts in every cell (overrides)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="grid: run these start seeds in every cell instead of 0 .. n-1")
    parser.add_argument("--json", default=None, help="also write all rows and stats here")
    parser.add_argument("--clearances", type=float, nargs="+", default=CLEARANCES_UM,
                        help="grid clearances, um (a subset of the full grid)")
    parser.add_argument("--tilts", type=float, nargs="+", default=TILTS_DEG,
                        help="grid tilt ranges, deg")
    parser.add_argument("--rows", default=None,
                        help="JSON-lines file of finished episodes: appended as they finish, "
                             "and episodes already in it are not run again (resume, merge runs)")
    parser.add_argument("--sensitivity-keys", nargs="+", choices=tuple(SENSITIVITY),
                        default=tuple(SENSITIVITY), help="parameters of the sensitivity table")
    parser.add_argument("--no-run", action="store_true",
                        help="simulate nothing: print the tables from the episodes in --rows "
                             "(cells report how many starts they have)")
    parser.add_argument("--figure", default=None, metavar="NAME",
                        help="also write the cells' figures to docs/figures/NAME.json "
                             "(benchmarks/figures.py)")
    parser.add_argument("--no-half-dt", action="store_true",
                        help="grid: the default timestep only (no dt/2 column)")
    parser.add_argument("--substeps", action="store_true",
                        help="also read the penetration after every physics substep (slower)")
    parser.add_argument("--set", nargs="+", default=[], metavar="FIELD=VALUE",
                        help="task settings other than the package defaults for every cell "
                             "(SimTaskConfig field names: --set timestep_s=0.00025 timeconst_s=0.001)")
    args = parser.parse_args(argv)
    if args.no_run and not args.rows:
        parser.error("--no-run needs --rows")
    sets = {}
    for item in args.set:
        name, sep, value = item.partition("=")
        if not sep:
            parser.error(f"--set {item!r} is invalid: expected FIELD=VALUE")
        try:
            sets[name] = json.loads(value)
        except json.JSONDecodeError:
            sets[name] = value
    try:
        base = SimTaskConfig.from_overrides(**sets)
    except (TypeError, ValueError) as e:
        parser.error(f"--set: {e}")

    default_tilt = base.start.tilt_range_deg
    n_default, n_other, n_sens = (10, 4, 6) if args.quick else (100, 30, 30)
    if args.starts is not None:
        n_default = n_other = n_sens = args.starts
    jobs = []
    if args.only in (None, "grid"):
        jobs += grid_jobs(n_default, n_other, default_tilt, args.clearances, args.tilts, sets, args.seeds,
                          half_dt=not args.no_half_dt)
    if args.only in (None, "sensitivity"):
        jobs += sensitivity_jobs(n_sens, args.sensitivity_keys, sets)
    global SUBSTEPS
    SUBSTEPS = args.substeps
    done, other = {}, 0
    if args.rows and os.path.exists(args.rows):
        with open(args.rows) as f:
            for line in f:
                if line.strip():
                    row = json.loads(line)
                    if row.get("env") != ENV_ID or (SUBSTEPS and "penetration_substep_um" not in row):
                        other += 1  # another environment (or no substep reading): simulated again
                        continue
                    done[row["key"]] = row
    if other:
        print(f"{other} rows of {args.rows} were simulated in another environment (or without "
              "--substeps): not reused", file=sys.stderr)
    if args.no_run:
        jobs = [job for job in jobs if job.episode_key in done]
    todo = {}
    for job in jobs:
        if job.episode_key not in done:
            todo.setdefault(job.episode_key, job)
    # Grid: longest first keeps the pool busy to the end. Sensitivity: one cell after the
    # other (in the order of --sensitivity-keys), so an interrupted run leaves whole cells.
    order = {cell: i for i, cell in enumerate(dict.fromkeys(j.cell for j in jobs))}
    todo = sorted(todo.values(),
                  key=lambda j: (j.cell[0] == "sensitivity" and order[j.cell], j.policy != "push",
                                 dict(j.overrides).get("clearance_um", 6.0)))
    print(f"{len(jobs)} cell episodes, {len(todo)} to simulate", file=sys.stderr)
    start = time.time()
    out = open(args.rows, "a") if args.rows else None
    with mp.get_context("fork").Pool(args.workers) as pool:
        for i, row in enumerate(pool.imap_unordered(run_job, todo, chunksize=1), 1):
            done[row["key"]] = row
            if out is not None:
                out.write(json.dumps(row) + "\n")
                out.flush()
            if i % 50 == 0 or i == len(todo):
                print(f"  {i}/{len(todo)} episodes, {time.time() - start:.0f} s", file=sys.stderr)
    if out is not None:
        out.close()

    stats: dict = {}
    rows = [done[job.episode_key] for job in jobs]
    for job, row in zip(jobs, rows):
        stats.setdefault(job.cell, {}).setdefault(job.policy, []).append(row)
    stats = {cell: {p: summarize(r) for p, r in by.items()} for cell, by in stats.items()}

    print(f"\nFidelity of the simulated task ({'settings ' + ' '.join(args.set) + ' on the ' if sets else ''}"
          f"defaults: friction {base.contact.friction}, "
          f"k_rot {base.controller.rotational_stiffness_nm_per_rad} N*m/rad, wiggle std "
          f"{base.actions.wiggle_torque_std_nm} N*m, timeconst {base.contact.timeconst_s} s, "
          f"x/y +-{base.start.xy_range_mm} mm, limit {base.episode.time_limit_s} s)")
    grid = {k: v for k, v in stats.items() if k[0] == "grid"}
    if grid:
        print("\nclearance tilt  dt_ms   n | pen_max_um" + (" (per step / per substep)" if SUBSTEPS else "")
              + " | push succ/jam % | expert succ % (median/p90 s) | push jam depth mm | creep um/s")
        for cell in sorted(grid):
            _, c, tilt, step = cell
            s = grid[cell]
            depth = s.get("push", {}).get("jam_depth_mm")
            creep = s.get("push", {}).get("creep_um_per_s_median")
            pen = max(v["penetration_max_um"] for v in s.values())
            fine = [v["penetration_substep_max_um"] for v in s.values()]
            pen_text = f"{pen:.2f}" + (f" / {max(fine):.2f}" if fine and None not in fine else "")
            print(f"{c:6.0f} um {tilt:4.1f}  {step * 1e3:5.3f} {cell_n(s):>4} | {pen_text:>10} | "
                  f"{fmt_cell(s, 'push'):>15} | {fmt_cell(s, 'expert'):>24} | "
                  f"{'-' if depth is None else f'{depth[0]:.2f}-{depth[1]:.2f}':>17} | "
                  f"{'-' if creep is None else f'{creep:.2f}'}")
        print("\nhalving dt, change of success rate (points): push / expert")
        for c, tilt in itertools.product(CLEARANCES_UM, TILTS_DEG):
            pair = [k for k in grid if k[1] == c and k[2] == tilt]
            if len(pair) == 2:
                a, b = sorted(pair, key=lambda k: -k[3])
                d = [f"{100 * (grid[b][p]['success'] - grid[a][p]['success']):+6.1f}"
                     if p in grid[a] and p in grid[b] else "     -" for p in ("push", "expert")]
                print(f"{c:6.0f} um {tilt:4.1f}: {d[0]} / {d[1]}")
        over = {cell: s for cell, s in grid.items()
                if any(v.get("penetration_over_target", 0) for v in s.values())}
        if over:
            print(f"\nepisodes over {PENETRATION_TARGET_UM:g} um penetration: push / expert")
            for cell in sorted(over):
                _, c, tilt, step = cell
                n = [f"{over[cell][p]['penetration_over_target']}/{over[cell][p]['n']}"
                     if p in over[cell] else "-" for p in ("push", "expert")]
                print(f"{c:6.0f} um {tilt:4.1f}  {step * 1e3:5.3f}: {n[0]} / {n[1]}")
    sens = {k: v for k, v in stats.items() if k[0] == "sensitivity"}
    if sens:
        print(f"\nsensitivity at 6 um, +-{default_tilt} deg | n | push succ/jam % | "
              "expert succ % (median/p90 s) | pen_max_um")
        for cell in sorted(sens):
            _, key, value = cell
            s = sens[cell]
            lo, hi = s["expert"]["success_ci95"] if "expert" in s else (math.nan, math.nan)
            pen = max(v["penetration_max_um"] for v in s.values())
            print(f"{key} = {value:<6} | {cell_n(s)} | {fmt_cell(s, 'push'):>15} | "
                  f"{fmt_cell(s, 'expert'):>24} [CI {lo * 100:.0f}-{hi * 100:.0f}] | {pen:.2f}")
    print(f"\n{len(todo)} episodes simulated in {time.time() - start:.0f} s with {args.workers} workers")
    print(f"measured in: {describe(MEASURED_IN)}")
    if args.figure:
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        from figures import command_line
        from figures import write as write_figure

        cells = [{"cell": list(cell), **json.loads(json.dumps(by))} for cell, by in sorted(stats.items())]
        command = command_line("fidelity.py", argv)
        path = write_figure(args.figure, {"substeps": SUBSTEPS, "cells": cells}, command, [MEASURED_IN])
        print(f"wrote {path}", file=sys.stderr)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "stats": {str(k): v for k, v in stats.items()},
                       "environment": MEASURED_IN, "argv": sys.argv[1:] if argv is None else list(argv)},
                      f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
