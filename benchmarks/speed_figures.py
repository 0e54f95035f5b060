"""The README's speed and latency rows, rendered from their figure files (benchmarks/figures.py).

``ROWS``: (figure file name, function of its JSON -> [(what, value), ...]), in the README's order.
Each file is written by its benchmark with ``--figure NAME``:

    python benchmarks/env_speed.py --steps 1000 --batch 1 8 16 --repeats 3 --figure env_speed
    python benchmarks/train_profile.py --workers 1 auto --figure train_profile
    python benchmarks/eval_scaling.py --repeats 3 --checkpoint outputs/train/latest --with-expert \
        --figure eval_scaling
    python benchmarks/cli_latency.py --figure cli_latency
    python benchmarks/policy_latency.py --figure policy_latency
    python benchmarks/link.py --figure link

Every value starts with the date it was measured (the machine's speed drifts).
"""

from __future__ import annotations


def _date(fig: dict) -> str:
    return fig["written_utc"][:10]


def _load(value) -> str:
    """The 1-minute load average of ``value`` (a number or ``os.getloadavg()``'s three)."""
    return f"{(value[0] if isinstance(value, (list, tuple)) else value):.1f}"


def _x(value) -> str:
    return "n/a" if value is None else f"{value:.2f}×"


def env_speed_rows(fig: dict) -> list[tuple[str, str]]:
    """benchmarks/env_speed.py: each TorchRL loop with the transforms against the dm_control
    loop, and the real-time factors of the physics alone and of the batched env."""
    v = fig["values"]
    loops = {loop["loop"]: loop for loop in v["loops"]}
    physics = v["loops"][0]
    batched = [b for b in v["batches"] if b != 1]
    envs = [(f"num_envs={b}", loops[f"PegInHoleEnv num_envs={b} + transforms"]) for b in batched]
    if 1 in v["batches"]:
        envs.append(("unbatched", loops["PegInHoleEnv num_envs=1 + transforms"]))
    envs.append(("`DMControlWrapper` + transforms", loops["torchrl DMControlWrapper + transforms"]))
    setting = (f"{v['steps']} steps of the scripted expert, median of {v['repeats']}, load "
               f"{_load(v['load_average'])}")
    names = " / ".join(name for name, _ in envs)
    out = [(f"TorchRL env with the transforms vs the dm_control loop ({setting}): `PegInHoleEnv` {names}",
            f"{_date(fig)}: " + " / ".join(_x(loop["vs_dm_control"]) for _, loop in envs))]
    factors = [f"{physics['x_real_time']:.1f}× ({physics['steps_per_s']:.0f} steps/s)",
               *(f"{loops[f'PegInHoleEnv num_envs={b} + transforms']['x_real_time']:.1f}×" for b in batched)]
    out.append(("real-time factor, one core: physics alone (`mj_step`) / TorchRL env with transforms, "
                + " / ".join(f"num_envs={b}" for b in batched), f"{_date(fig)}: " + " / ".join(factors)))
    return out


def _success(run: dict) -> str:
    rate, n = run["eval_success_rate"], run.get("eval_episodes")
    return f"{round(rate * n)}/{n}" if n else f"{100 * rate:.0f} %"


def train_profile_rows(fig: dict) -> list[tuple[str, str]]:
    """benchmarks/train_profile.py: each profiled run's wall, training and physics-only time,
    wall over physics, and its held-out result."""
    runs = fig["values"]["runs"]
    labels = " / ".join(f"`{' '.join(r['overrides'])}`" if r["overrides"] else "default" for r in runs)
    loads = " / ".join(_load(r["load_avg_1min"]) for r in runs)
    back = f"{len(runs)} runs back to back" if len(runs) > 1 else "one run"
    ratios = " / ".join("n/a" if r["wall_over_physics"] is None else f"{r['wall_over_physics']:.2f}"
                        for r in runs)
    times = "; ".join(" / ".join(f"{r[key]:.0f}" for r in runs) + " s"
                      for key in ("wall_s", "train_wall_s", "physics_s"))
    out = [(f"`peg-train` under the profiler ({labels}; {back}, load {loads}): wall time; training time; "
            "physics-only time; wall over physics", f"{_date(fig)}: {times}; {ratios}")]
    evaluated = [r for r in runs if r["eval_success_rate"] is not None]
    if evaluated:
        out.append((f"the same run{'s' if len(runs) > 1 else ''}: held-out success, mean insertion time",
                    " / ".join(f"{_success(r)}, {r['eval_insertion_time_mean_s']:.1f} s" for r in evaluated)))
    return out


def eval_scaling_rows(fig: dict) -> list[tuple[str, str]]:
    """benchmarks/eval_scaling.py: the batched evaluation's speed-up at the most workers over
    the fewest, per policy, with its physics and MuJoCo's batch alone."""
    v = fig["values"]
    first, last = v["workers"][0], v["workers"][-1]

    def at(rows: list, workers: int) -> dict:
        return next(r for r in rows if r["workers"] == workers)

    policies = v["policies"]
    what = (f"{v['episodes']}-start batched evaluation, {last} workers vs {first} (median of {v['repeats']}, "
            f"load {_load(v['load_average'])}, {v['cores']} cores): "
            + " / ".join(p["policy"] for p in policies))
    speed = " / ".join(_x(at(p["by_workers"], last)["speed_up"]) for p in policies)
    physics = " / ".join(_x(at(p["by_workers"], last)["physics_speed_up"]) for p in policies)
    alone = _x(at(v["batch_alone"], last)["speed_up"])
    return [(what, f"{_date(fig)}: {speed} (the physics in it {physics}; the machine gives the batch alone "
                   f"{alone})")]


def cli_latency_rows(fig: dict) -> list[tuple[str, str]]:
    """benchmarks/cli_latency.py: launch to exit of a command line with a typo."""
    v = fig["values"]
    commands = v["commands"]
    codes = sorted({code for c in commands for code in c["exit_codes"]})
    what = ("a typo on the command line to its one-line error ("
            + " / ".join(f"`{c['command']}`" for c in commands)
            + f", exit {', '.join(map(str, codes))}; {v['repeats']} launches each, load "
              f"{_load(v['load_average'])}): median (min–max)")
    return [(what, f"{_date(fig)}: " + " / ".join(f"{c['wall_s_median']:.2f} s ({c['wall_s_min']:.2f}–"
                                                  f"{c['wall_s_max']:.2f})" for c in commands))]


def policy_latency_rows(fig: dict) -> list[tuple[str, str]]:
    """benchmarks/policy_latency.py: wall-clock p50 / p99 of the network and the sampling actor."""
    v = fig["values"]
    paths = (("network", "network"), ("actor", "sampling actor"))
    threads = f"{v['threads']} thread" + ("s" if v["threads"] != 1 else "")
    what = (f"policy forward latency, batch {v['batch']}, CPU, {threads}, {v['iters']} calls (load "
            f"{_load(v['load_avg_1min'])}): wall p50 / p99, " + " / ".join(label for _, label in paths))
    return [(what, f"{_date(fig)}: " + "; ".join(
        f"{v['paths'][key]['wall_p50_us'] / 1e3:.2f} / {v['paths'][key]['wall_p99_us'] / 1e3:.2f} ms"
        for key, _ in paths))]


def link_rows(fig: dict) -> list[tuple[str, str]]:
    """benchmarks/link.py: the round trip of the link alone, the loop rate, cut → safe-stop."""
    v = fig["values"]
    hold, run, cut = v["round_trip"]["HOLD"], v["round_trip"]["RUN"], v["cut"]
    what = (f"hardware link over loopback, real time, {v['round_trip_replies']} for replies (load "
            f"{_load(v['load_average'])}, {v['cpus']} CPUs): round trip p50 / p99 (HOLD, {hold['n']} at "
            f"100 Hz), loop rate (RUN), cut → safe-stop max ({cut['stopped']} of {cut['cuts']} cuts)")
    return [(what, f"{_date(fig)}: {hold['rtt_us_p50'] / 1e3:.2f} / {hold['rtt_us_p99'] / 1e3:.2f} ms, "
                   f"{run['loop_rate_hz']:.1f} Hz, {cut['cut_to_safe_stop_ms_max']:.1f} ms")]


ROWS: list = [("env_speed", env_speed_rows), ("train_profile", train_profile_rows),
              ("eval_scaling", eval_scaling_rows), ("cli_latency", cli_latency_rows),
              ("policy_latency", policy_latency_rows), ("link", link_rows)]
