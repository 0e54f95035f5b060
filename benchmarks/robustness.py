"""Robustness to a non-ideal cell (``env/robot``, docs/robustness.md): the scripted expert,
the default GAIL policy, BC and GAIL trained with domain randomisation (the same 8 demos'
seeds, the same 20 episodes), each on the same held-out starts under each factor of the
cell alone at two levels and under the full ``yrc1000`` preset: success with its 95 %
interval, mean insertion time, jams. Prints the tables and writes them as the figure file
``docs/figures/robustness.json`` (``--section NAME``: ``robustness_NAME.json``), from which
benchmarks/figures.py renders docs/robustness.md's tables, and docs/robustness.png (success
and time against each factor).

    python benchmarks/robustness.py                       # trains what is missing, 100 starts
    python benchmarks/robustness.py --jobs 2 --episodes 100
    python benchmarks/robustness.py --policies expert --conditions ideal yrc1000 --episodes 20

Every (policy, condition) result is saved in ``outputs/benchmarks/robustness/evals/`` with
its settings (:func:`cell_settings`) and the environment it was measured in
(:func:`peg_torchrl.provenance.environment`: package versions, the digest of the code this
script runs, itself included, what decides the floats and torch's threads), and reused only
when both are this run's: otherwise the run says which key differs and measures it again.
The trained policies are ``peg-train`` runs in ``outputs/benchmarks/robustness/train/<policy>``.
Where ``outputs/`` is gone (a fresh clone), the cells of the committed figure file stand in
for their saved results when each is the same measurement (:func:`cell_key`: its settings
and environment), so a table longer than one machine's day is finished by running the same
command again: it retrains the policies (the same network on the same platform and code)
and measures only the cells still missing.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import math
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "outputs" / "benchmarks" / "robustness"
sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/figures.py


def figure_name(section=None) -> str:
    """The figure file of the main table (``robustness``) or of ``--section NAME``."""
    return "robustness" if section is None else f"robustness_{section}"

#: The F/T sensor's errors in the yrc1000 preset (its stress level: five times each).
SENSOR = {"force_noise_n": 0.1, "torque_noise_nm": 0.005, "force_bias_n": 0.2, "torque_bias_nm": 0.01,
          "force_drift_n_per_sqrt_s": 0.02, "torque_drift_nm_per_sqrt_s": 0.001, "force_resolution_n": 0.02,
          "torque_resolution_nm": 0.001, "compensation_error_n": 0.1}
#: The yrc1000 preset (peg_torchrl.envs.cell.ROBOT_PRESETS) as factors: a factor at
#: "preset" is its value in the preset, at "stress" a harsher one; everything else ideal.
FACTORS = {
    "latency": ({"latency_periods": 1}, {"latency_periods": 3}),
    "lag": ({"wrench_lag_s": 0.08}, {"wrench_lag_s": 0.2}),
    "link jitter": ({"late_probability": 0.01}, {"late_probability": 0.1}),
    "F/T sensor": (SENSOR, {k: 5 * v for k, v in SENSOR.items()}),
    "pose resolution": ({"pose_resolution_um": 1.0, "angle_resolution_deg": 0.0001},
                        {"pose_resolution_um": 10.0, "angle_resolution_deg": 0.01}),
    "hole estimate": ({"hole_position_error_um": 50.0, "hole_angle_error_deg": 0.05},
                      {"hole_position_error_um": 200.0, "hole_angle_error_deg": 0.2}),
    "clearance": ({"clearance_range_um": [4.0, 8.0]}, {"clearance_range_um": [3.0, 12.0]}),
    "friction": ({"friction_range": [0.04, 0.1]}, {"friction_range": [0.1, 0.3]}),
}
LEVELS = ("preset", "stress")


def conditions() -> dict[str, dict]:
    """Condition name -> robot model overrides (on the ideal cell)."""
    out = {"ideal": {}, "yrc1000": "yrc1000"}
    for factor, levels in FACTORS.items():
        for level, robot in zip(LEVELS, levels):
            out[f"{factor}: {level}"] = robot
    return out


#: The domain randomisation of ``gail_dr``: from the ideal cell to twice the preset, per episode.
RANDOMIZE = {"latency_periods": [0, 2], "wrench_lag_s": [0.0, 0.16], "late_probability": [0.0, 0.02],
             "force_noise_n": [0.0, 0.2], "torque_noise_nm": [0.0, 0.01], "force_bias_n": [0.0, 0.4],
             "torque_bias_nm": [0.0, 0.02], "force_drift_n_per_sqrt_s": [0.0, 0.04],
             "torque_drift_nm_per_sqrt_s": [0.0, 0.002], "force_resolution_n": [0.0, 0.04],
             "torque_resolution_nm": [0.0, 0.002], "compensation_error_n": [0.0, 0.2],
             "pose_resolution_um": [0.0, 2.0], "angle_resolution_deg": [0.0, 0.0002],
             "hole_position_error_um": [0.0, 100.0], "hole_angle_error_deg": [0.0, 0.1],
             "clearance_um": [4.0, 8.0], "friction": [0.04, 0.1]}


def _list(value) -> str:
    return "[" + ",".join(repr(v) for v in value) + "]"


#: policy -> peg-train overrides (seed 0, defaults otherwise: 8 scripted demos, 20 episodes)
TRAIN = {
    "gail": ["algo=gail"],
    "bc": ["algo=bc"],
    # the same demos as the others (recorded in the ideal cell), its 20 episodes randomised
    "gail_dr": ["algo=gail"] + [f"env.randomize.{k}={_list(v)}" for k, v in RANDOMIZE.items()],
}
#: The wrist as a remote centre of compliance (the compliance centre at the peg's tip: the
#: tool frame of the YRC1000's impedance control set there), which widened the expert's
#: friction range in benchmarks/friction_range.py: its demos, training and evaluation.
RCC = {"compliance_offset_mm": 0.0}
TRAIN["gail_dr_rcc"] = [*TRAIN["gail_dr"], "env.task.controller.compliance_offset_mm=0.0",
                        "demos.path=data/demos/scripted_rcc"]
#: policy -> the task settings it is evaluated with (make_env keywords; the default wrist otherwise)
EVAL_TASK = {"expert_rcc": RCC, "gail_dr_rcc": RCC}
POLICIES = ("expert", "gail", "bc", "gail_dr", "expert_rcc", "gail_dr_rcc")
#: the policies of the main table (the others: ``--section``)
MAIN_POLICIES = ("expert", "gail", "bc", "gail_dr")
LABELS = {"expert": "scripted expert", "gail": "GAIL (default)", "bc": "BC",
          "gail_dr": "GAIL + randomisation", "expert_rcc": "scripted expert, RCC wrist",
          "gail_dr_rcc": "GAIL + randomisation, RCC wrist"}


def is_expert(policy: str) -> bool:
    return policy.startswith("expert")


def compose(overrides):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module

    from peg_torchrl.conf_schema import register

    register()
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        return hydra_compose(config_name="config", overrides=overrides)


def trained_elsewhere(policy: Path) -> list[str]:
    """What differs between the environment ``policy`` (a ``policy.pt``) was trained in and
    this one (versions, code digest, CPU); a file that records none differs in everything."""
    from peg_torchrl.artifacts.policy import read_policy_file
    from peg_torchrl.provenance import differences, environment

    recorded = read_policy_file(policy).get("environment")
    return ["no environment recorded"] if not recorded else differences(recorded, environment())


def train_policy(name: str) -> str:
    """The policy file of ``name``, trained now when its run has not finished (an
    interrupted run is started again) or was trained in another environment or code."""
    import shutil

    import torch

    from peg_torchrl.trainers import train

    torch.set_num_threads(1)
    run_dir = OUT / "train" / name
    policy = run_dir / "policy.pt"
    changed = trained_elsewhere(policy) if policy.exists() else []
    if changed:
        print(f"{policy} was trained in another environment ({'; '.join(changed)}): training it again",
              file=sys.stderr, flush=True)
    if not policy.exists() or changed:
        shutil.rmtree(run_dir, ignore_errors=True)
        cfg = compose([*TRAIN[name], "seed=0", "progress=false", "env.workers=1"])
        t0 = time.time()
        train(cfg, run_dir)
        print(f"trained {name} in {time.time() - t0:.0f} s: {run_dir}", flush=True)
    return str(policy)


def _digest(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def weights_digest(policy_file: str) -> str:
    """A digest of the network a policy file holds (its builder, arguments and weights; ``""``
    for the scripted expert), not of the file: the file records the commit it was trained at,
    the network does not, so the same training at another commit of the same code gives the
    same digest."""
    if not policy_file:
        return ""
    from peg_torchrl.artifacts import read_policy_file

    data = read_policy_file(policy_file)
    h = hashlib.sha256(json.dumps([data.get(k) for k in ("builder", "kwargs", "input_shapes", "n_actions")],
                                  sort_keys=True, default=str).encode())
    for name, tensor in sorted(data["state_dict"].items()):
        h.update(f"{name} {tensor.dtype} {tuple(tensor.shape)}".encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


#: The scripted expert's seed in every evaluation (its exploration noise is off: ε = 0).
EXPERT_SEED = 0


@functools.cache
def eval_seed() -> int:
    """The held-out starts' seed: ``peg-train``'s ``eval.seed``."""
    return int(compose([]).eval.seed)


def cell_settings(policy: str, robot, episodes: int, batch: int, weights: str) -> dict:
    """Everything besides the environment that one (policy, condition) result is measured
    with: the cell's robot model, the task settings of the policy's evaluation
    (:data:`EVAL_TASK`: the RCC wrist), the starts (their number and seed), the simulations
    stepped together, and the policy: the scripted expert's seed, or the network it runs
    (:func:`weights_digest`)."""
    actor = {"scripted_expert_seed": EXPERT_SEED} if is_expert(policy) else {"network": weights}
    return {"robot": robot, "task": EVAL_TASK.get(policy, {}), "episodes": episodes, "eval_seed": eval_seed(),
            "batch": min(batch, episodes), "policy": actor}


def cell_key(settings: dict, env: dict) -> str:
    """What makes two results of one (policy, condition) the same measurement: its settings
    (:func:`cell_settings`) and the environment's :data:`~peg_torchrl.provenance.FIGURE_KEYS`
    (versions, the digest of the code the benchmark runs, what decides the floats, threads)."""
    from peg_torchrl.provenance import environment_id

    blob = json.dumps([settings, environment_id(env)], sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def from_figure(figure: Optional[dict], policy: str, condition: str, key: str) -> Optional[dict]:
    """The cell of ``figure`` (a figure file this benchmark wrote) measured as ``key`` says, as
    a result without its episodes (``figure_cell``: the summary; ``environment``: where it
    was measured), or ``None``. Lets a table that takes longer than a machine keeps its
    ``outputs/`` be finished from its committed figure file."""
    if not figure:
        return None
    for cell in figure["values"]["cells"]:
        if (cell["policy"], cell["condition"], cell.get("key")) == (policy, condition, key):
            env = figure["environments"][cell["measured_in"]]
            summary = {k: v for k, v in cell.items() if k not in ("key", "measured_in")}
            return {"policy": policy, "condition": condition, "episodes": cell["episodes"],
                    "environment": env, "key": key, "figure_cell": summary, "stale": []}
    return None


def evaluate(policy: str, condition: str, settings: dict, policy_file: str, traces: int,
             measured_in: dict) -> dict:
    """One (policy, condition) measured with ``settings`` (:func:`cell_settings`: its
    ``episodes`` held-out starts from ``eval_seed``); ``measured_in``: the environment the
    benchmark started in (its code is what runs)."""
    import torch

    from peg_torchrl.artifacts import load_eval_policy
    from peg_torchrl.envs import ScriptedExpert, make_env
    from peg_torchrl.evaluation.metrics import evaluate_policy

    torch.set_num_threads(1)
    robot, episodes, seed = settings["robot"], settings["episodes"], settings["eval_seed"]
    env = make_env(seed, num_envs=settings["batch"], workers=1, robot=robot, **settings["task"])
    actor = (ScriptedExpert(seed=settings["policy"]["scripted_expert_seed"]).as_module() if is_expert(policy)
             else load_eval_policy(policy_file).actor)
    t0 = time.time()
    summary, results = evaluate_policy(env, actor, episodes, seed, traces=traces)
    env.close()
    out = {"policy": policy, "condition": condition, "settings": settings, "robot": robot,
           "task": settings["task"], "episodes": episodes, "seed": seed,
           "policy_file": policy_file and str(Path(policy_file).relative_to(ROOT)),
           "policy_sha256": policy_file and _digest(policy_file), "summary": summary.to_dict(),
           "results": [r.to_dict() for r in results], "wall_s": time.time() - t0,
           "environment": measured_in}
    traced = [dict(outcome=r.outcome, **{k: v.tolist() for k, v in r.trace.items()})
              for r in results if r.trace is not None]
    if traced:
        out["traces"] = traced
    return out


def priority(condition: str) -> int:
    """Evaluation order: the ideal and yrc1000 cells, then each factor's stress level, then its
    preset level (an interrupted run has the headline first; a rerun resumes from the rest)."""
    return 0 if condition in ("ideal", "yrc1000") else (1 if condition.endswith("stress") else 2)


def result_path(policy: str, condition: str) -> Path:
    safe = condition.replace(": ", "_").replace(" ", "_").replace("/", "")
    return OUT / "evals" / f"{policy}__{safe}.json"


def saved(policy: str, condition: str, settings: dict, now: dict, allow_stale: bool = False):
    """The saved result of (``policy``, ``condition``) when its settings are ``settings``
    (:func:`cell_settings`) and its environment ``now`` (with ``allow_stale``, another
    environment too: ``stale`` names what changed); else ``None``, saying on stderr which
    key differs (a damaged file: what is wrong with it)."""
    path = result_path(policy, condition)
    if not path.exists():
        return None
    return reusable(path, settings, now, allow_stale)


def reusable(path: Path, settings: dict, now: dict, allow_stale: bool = False) -> Optional[dict]:
    """The result saved at ``path`` when it was measured with ``settings`` in ``now`` (see
    :func:`saved`), else ``None`` with the reason on stderr."""
    from peg_torchrl.provenance import differences

    try:
        out = json.loads(path.read_text())
        recorded, env = out["settings"], out["environment"]
        if not isinstance(recorded, dict) or not isinstance(env, dict):
            raise TypeError("its settings or environment is not a mapping")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"{path}: not a result this benchmark can reuse ({type(exc).__name__}: {exc}): measuring it "
              "again", file=sys.stderr)
        return None
    missing = "not recorded"
    differ = [f"{k} {recorded.get(k, missing)!r} -> {settings.get(k)!r}"
              for k in sorted(set(recorded) | set(settings)) if recorded.get(k, missing) != settings.get(k)]
    if differ:
        print(f"{path}: measured with other settings ({'; '.join(differ)}): measuring it again",
              file=sys.stderr)
        return None
    changed = differences(env, now)
    if changed and not allow_stale:
        print(f"{path}: measured in another environment ({'; '.join(changed)}): measuring it again",
              file=sys.stderr)
        return None
    out["stale"] = changed
    return out


def write(out: dict) -> None:
    write_result(result_path(out["policy"], out["condition"]), out)


def write_result(path: Path, out: dict) -> None:
    """``out`` as JSON at ``path``, atomically (temp file, rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(out, indent=1))
    tmp.replace(path)


# --- the report -----------------------------------------------------------------------------------
#: the episode's drawn friction, under ``yrc1000``: the bins the report slices success by
FRICTION_BINS = ((0.04, 0.06), (0.06, 0.08), (0.08, 0.1))


def success_time(out: dict) -> tuple[float, float]:
    """Success rate and the mean insertion time of the successful episodes (s)."""
    if "figure_cell" in out:  # a figure file writes a mean over no successes as null
        mean = out["figure_cell"]["time_successes_mean_s"]
        return out["figure_cell"]["success"], (math.nan if mean is None else mean)
    won = [r["duration_s"] for r in out["results"] if r["success"]]
    return out["summary"]["success_rate"], (sum(won) / len(won) if won else math.nan)


def summarise(out: dict) -> dict:
    """One (policy, condition) result as the figure file keeps it: success, its interval,
    the mean insertion time (failures at the limit) and of the successes, jams, and under a
    randomised cell the successes per bin of the episode's drawn friction."""
    if "figure_cell" in out:
        return dict(out["figure_cell"])
    s = out["summary"]
    cell = {"policy": out["policy"], "condition": out["condition"], "episodes": out["episodes"],
            "success": s["success_rate"], "success_ci95": list(s["success_ci95"]),
            "time_mean_s": s["insertion_time_mean_s"], "time_successes_mean_s": success_time(out)[1],
            "jams": s["outcomes"].get("jam", 0), "stale": list(out.get("stale") or [])}
    episodes = out["results"]
    if episodes and episodes[0].get("cell"):
        bins = []
        for lo, hi in FRICTION_BINS:
            inside = [e for e in episodes if lo <= e["cell"]["friction"] < hi or
                      (hi == FRICTION_BINS[-1][1] and e["cell"]["friction"] == hi)]
            bins.append([sum(e["success"] for e in inside), len(inside)])
        cell["friction_bins"] = bins
    return cell


def cell_environments(results: dict, policies, names) -> list:
    """The distinct environments of the results, in table order: the figure file's
    ``environments``, which each cell's ``measured_in`` indexes."""
    envs = []
    for p in policies:
        for n in names:
            env = results.get((p, n), {}).get("environment")
            if env is not None and env not in envs:
                envs.append(env)
    return envs


def figure_values(results: dict, policies, names, episodes: int) -> dict:
    """The values of ``docs/figures/robustness[_SECTION].json`` (benchmarks/figures.py renders
    docs/robustness.md's tables from them with :func:`report`): a cell per result, with its
    ``key`` (:func:`cell_key`, when known) and ``measured_in`` (its index in
    :func:`cell_environments`), so that a later run can reuse it (:func:`from_figure`)."""
    envs, cells = cell_environments(results, policies, names), []
    for p in policies:
        for n in names:
            if (p, n) in results:
                out, cell = results[(p, n)], summarise(results[(p, n)])
                if out.get("key"):
                    cell["key"] = out["key"]
                if out.get("environment") is not None:
                    cell["measured_in"] = envs.index(out["environment"])
                cells.append(cell)
    return {"episodes": episodes, "policies": list(policies), "conditions": list(names), "cells": cells}


def _finite(seconds: Optional[float]) -> bool:
    """A mean time that exists: ``None`` (figure file) or NaN (a cell without successes) does not."""
    return seconds is not None and math.isfinite(seconds)


def _seconds(seconds: Optional[float]) -> str:
    return f"{seconds:.2f} s" if _finite(seconds) else "no successes"


def _cell_text(c: dict) -> str:
    lo, hi = c["success_ci95"]
    return (f"{c['success'] * 100:.0f} % [{lo * 100:.0f}, {hi * 100:.0f}], "
            f"{c['time_mean_s']:.1f} s, {c['jams']} jams")


def report(values: dict, command: str) -> str:
    """The tables of one robustness figure file (``values``: :func:`figure_values`)."""
    policies, names, episodes = values["policies"], values["conditions"], values["episodes"]
    cells = {(c["policy"], c["condition"]): c for c in values["cells"]}
    lines = [f"Measured with `{command}`; each cell: success [95 % Wilson interval], mean insertion time "
             f"(failures at the 30 s limit), jams, on the same {episodes} held-out starts (`eval.seed`).", ""]
    lines.append("| condition | " + " | ".join(LABELS[p] for p in policies) + " |")
    lines.append("|---" * (len(policies) + 1) + "|")
    for name in names:
        row = [_cell_text(cells[(p, name)]) if (p, name) in cells else "n/a" for p in policies]
        lines.append(f"| {name} | " + " | ".join(row) + " |")
    lines += ["", "The `yrc1000` cell against the ideal one (the target: a randomisation-trained GAIL "
              "policy at ≥ 95 % and ≤ 1.2× its ideal-cell time; time: the mean of the successes):", ""]
    lines.append("| policy | ideal: success, time | yrc1000: success, time | time ratio |")
    lines.append("|---|---|---|---|")
    for p in policies:
        if (p, "ideal") in cells and (p, "yrc1000") in cells:
            a, b = cells[(p, "ideal")], cells[(p, "yrc1000")]
            t0, t1 = a["time_successes_mean_s"], b["time_successes_mean_s"]
            ratio = f"{t1 / t0:.2f}×" if _finite(t0) and _finite(t1) else "–"
            lines.append(f"| {LABELS[p]} | {a['success'] * 100:.0f} %, {_seconds(t0)} | "
                         f"{b['success'] * 100:.0f} %, {_seconds(t1)} | {ratio} |")
    lines += ["", "What breaks first (the factor whose stress level costs the most success):", ""]
    for p in policies:
        if (p, "ideal") not in cells:
            continue
        base = cells[(p, "ideal")]["success"]
        drops = [(base - cells[(p, f"{f}: stress")]["success"], f)
                 for f in FACTORS if (p, f"{f}: stress") in cells]
        if len(drops) < len(FACTORS):
            lines.append(f"- {LABELS[p]}: not known yet ({len(drops)} of the {len(FACTORS)} factors' stress "
                         "levels measured)")
        else:
            drop, factor = max(drops)
            lines.append(f"- {LABELS[p]}: {factor} (−{drop * 100:.0f} points at its stress level)")
    sliced = [p for p in policies if "friction_bins" in cells.get((p, "yrc1000"), {})]
    if sliced:
        lo_all, hi_all = FRICTION_BINS[0][0], FRICTION_BINS[-1][1]
        lines += ["", f"Under `yrc1000`, success by the episode's friction (drawn in {lo_all:g}–{hi_all:g}; "
                  "each episode's cell values are in its record):", "",
                  "| policy | " + " | ".join(f"μ {lo:g}–{hi:g}" for lo, hi in FRICTION_BINS) + " |",
                  "|---" * (len(FRICTION_BINS) + 1) + "|"]
        for p in sliced:
            row = [f"{won}/{n}" if n else "–" for won, n in cells[(p, "yrc1000")]["friction_bins"]]
            lines.append(f"| {LABELS[p]} | " + " | ".join(row) + " |")
    stale = sorted({"; ".join(c["stale"]) for c in values["cells"] if c.get("stale")})
    if stale:
        lines += ["", "**Stale** (reused with `--allow-stale`, measured in another environment than the "
                  "tree that wrote this report): " + " / ".join(stale) + "."]
    if values.get("trace"):
        lines += ["", f"![GAIL (default), start 0: the ideal cell and {values['trace']}]"
                  "(robustness_trace.png)"]
    return "\n".join(lines)


def plot(results: dict, policies, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    labels = ["ideal", *[f"{f}\n{lv}" for f in FACTORS for lv in LEVELS], "yrc1000"]
    keys = ["ideal", *[f"{f}: {lv}" for f in FACTORS for lv in LEVELS], "yrc1000"]
    for p in policies:
        s = [success_time(results[(p, k)])[0] * 100 if (p, k) in results else math.nan for k in keys]
        t = [success_time(results[(p, k)])[1] if (p, k) in results else math.nan for k in keys]
        axes[0].plot(range(len(keys)), s, "o-", label=LABELS[p])
        axes[1].plot(range(len(keys)), t, "o-", label=LABELS[p])
    axes[0].set_ylabel("success (%)")
    axes[1].set_ylabel("insertion time of successes (s)")
    axes[1].set_xticks(range(len(keys)), labels, rotation=60, fontsize=7)
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def worst_stress(results: dict, policy: str) -> Optional[str]:
    """The stress-level condition of the lowest success among ``policy``'s results."""
    stressed = [(success_time(results[(policy, f"{f}: stress")])[0], f"{f}: stress")
                for f in FACTORS if (policy, f"{f}: stress") in results]
    return min(stressed)[1] if stressed else None


def trace_plot(results: dict, policy: str, path: Path):
    """Start 0 of ``policy`` in the ideal cell beside the same start under the factor whose
    stress level costs it the most (depth, the wrist's Fz, the actions): what changes.
    Returns the condition shown (``None`` without traces)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base, worst = results.get((policy, "ideal")), worst_stress(results, policy)
    if base is None or worst is None or "traces" not in base:
        return None
    other = results[(policy, worst)]
    if "traces" not in other:
        return None
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for name, out in (("ideal", base), (worst, other)):
        trace = out["traces"][0]
        t = trace["t"]
        axes[0].plot(t, trace["depth"], label=f"{name} ({trace['outcome']})")
        axes[1].plot(t, [w[2] for w in trace["wrench"]], label=name)
        axes[2].plot(t, trace["action"], ".", markersize=2, label=name)
    axes[0].set_ylabel("depth (mm)")
    axes[1].set_ylabel("wrist Fz read (N)")
    axes[2].set_ylabel("action")
    axes[2].set_xlabel("time (s)")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"{LABELS[policy]}, held-out start 0")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policies", nargs="+", default=list(MAIN_POLICIES), choices=POLICIES)
    parser.add_argument("--section", default=None,
                        help="write docs/figures/robustness_SECTION.json (docs/robustness.md's "
                             "<!-- figures:robustness_SECTION: ... --> block) instead of the main "
                             "table's robustness.json (no plots)")
    parser.add_argument("--conditions", nargs="+", default=None, help="condition names (default: all)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--batch", type=int, default=25, help="simulations stepped together")
    parser.add_argument("--jobs", type=int, default=2, help="processes")
    parser.add_argument("--traces", type=int, default=3, help="episodes traced per result")
    parser.add_argument("--no-doc", action="store_true", help="print only; leave docs/ as it is")
    parser.add_argument("--allow-stale", action="store_true",
                        help="reuse saved results of another environment or code, named as stale in "
                             "the report")
    parser.add_argument("--report-only", action="store_true",
                        help="no evaluation: report the saved results that match this environment")
    args = parser.parse_args()
    table = conditions()
    names = args.conditions or list(table)
    unknown = [n for n in names if n not in table]
    if unknown:
        raise SystemExit(f"--conditions {unknown} are invalid: expected some of {list(table)}")
    import torch

    from peg_torchrl.provenance import environment

    torch.set_num_threads(1)  # what every training and evaluation runs with (train_policy, evaluate)
    measured_in = environment(entries=[__file__])  # at the start: the code every result is measured with
    if measured_in["dirty"]:
        print("the source tree has uncommitted changes: every result records dirty=True", file=sys.stderr)
    import figures

    # the figure file this run replaces: its cells measured as this run would measure them
    # (cell_key) are reused when outputs/ no longer holds them (a fresh clone of the tree)
    previous = figures.load(figure_name(args.section))
    results = {}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        running = {}
        files = {p: "" for p in args.policies if is_expert(p)}
        weights, settings = {}, {}
        for p in args.policies:
            if not is_expert(p) and not args.report_only:
                running[pool.submit(train_policy, p)] = ("train", p, None)

        pending = []  # (priority, policy, condition) of the evaluations whose policy is ready

        def queue(p):
            weights[p] = weights_digest(files[p])
            for name in names:
                settings[(p, name)] = cell_settings(p, table[name], args.episodes, args.batch, weights[p])
                key = cell_key(settings[(p, name)], measured_in)
                old = saved(p, name, settings[(p, name)], measured_in, args.allow_stale)
                if old is not None:
                    results[(p, name)] = {**old, "key": key if not old["stale"] else None}
                elif (kept := from_figure(previous, p, name, key)) is not None:
                    results[(p, name)] = kept
                else:
                    pending.append((priority(name), args.policies.index(p), p, name))
            pending.sort()

        def submit():  # keep the pool busy, the headline conditions first
            while pending and sum(kind == "eval" for kind, _, _ in running.values()) < args.jobs:
                _, _, p, name = pending.pop(0)
                future = pool.submit(evaluate, p, name, settings[(p, name)], files[p], args.traces,
                                     measured_in)
                running[future] = ("eval", p, name)

        if args.report_only:
            for p in args.policies:
                files[p] = "" if is_expert(p) else str(OUT / "train" / p / "policy.pt")
                if is_expert(p) or Path(files[p]).exists():
                    queue(p)
            pending.clear()
        else:
            for p in args.policies:
                if is_expert(p):
                    queue(p)
        submit()
        while running:
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                kind, p, name = running.pop(future)
                value = future.result()
                if kind == "train":
                    files[p] = value
                    queue(p)
                else:
                    write(value)
                    results[(p, name)] = {**value, "key": cell_key(value["settings"], value["environment"])}
                    print(f"{LABELS[p]:22s} {name:24s} {_cell_text(summarise(value))}  "
                          f"({value['wall_s']:.0f} s)", flush=True)
            submit()
    from figures import command_line

    command = command_line("robustness.py")
    values = figure_values(results, args.policies, names, args.episodes)
    if not args.section and not args.no_doc:
        plot(results, args.policies, ROOT / "docs" / "robustness.png")
        values["trace"] = trace_plot(results, "gail", ROOT / "docs" / "robustness_trace.png")
        kept = previous and previous["values"].get("trace")
        if values["trace"] is None and kept and kept == worst_stress(results, "gail") and all(
                "figure_cell" in results.get(("gail", c), {}) for c in ("ideal", kept)):
            values["trace"] = kept  # its plot, of the same two cells, stays as it is
    print(report(values, command))
    if not args.no_doc:
        name = figure_name(args.section)
        path = figures.write(name, values, command, cell_environments(results, args.policies, names))
        figures.render()
        plots = "" if args.section else " and docs/robustness.png"
        print(f"wrote {path}{plots}, rendered docs/robustness.md", file=sys.stderr)


if __name__ == "__main__":
    main()
