"""Episode statistics: success rate with a Wilson interval, insertion times (failures
counted at the time limit), jams, contact forces and penetration; the episode loop
:func:`run_episodes` that measures them on a TorchRL env.

Definitions (docs/evaluation.md):

- **insertion time**: seconds from the episode start to success; a failed episode counts
  the full time limit (the paper counts failed insertions in its "> 20 s").
- **outcome** of an episode: ``success``; ``physics_error`` (the simulation flagged a
  solver failure or excessive penetration); ``jam`` (failed with the tip below the hole's
  top surface and less than :data:`JAM_PROGRESS_MM` of descent in the last
  :data:`JAM_WINDOW_S` of the episode: stuck in the hole); ``slow`` (failed while still
  descending); ``not_engaged`` (failed with the tip never below the top surface).
  The jam rate is jams / all episodes.
- **max contact force**: the largest total normal force (N) of all peg–hole contacts at
  the end of a control step, from MuJoCo's ``mj_contactForce`` (simulation only: wedge
  forces are nearly invisible to the wrist sensor); **max wrist force**: the largest
  ``|(F_x, F_y, F_z)|`` (N) the wrist force/torque sensor read.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Optional

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import step_mdp

from peg_torchrl.envs.cell import EPISODE_FIELDS

#: A failed episode whose tip descended less than this (mm) in its last
#: :data:`JAM_WINDOW_S` is a jam (the same rule as ``benchmarks/fidelity.py``).
JAM_PROGRESS_MM = 0.02
#: The window (s) over which a jam's progress is measured.
JAM_WINDOW_S = 1.0
OUTCOMES = ("success", "jam", "slow", "not_engaged", "physics_error")
#: Keys of :attr:`EpisodeResult.trace` (arrays over the episode's steps).
TRACE_KEYS = ("t", "pose", "wrench", "commanded_wrench", "depth", "action")


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default)."""
    if n <= 0:
        raise ValueError(f"n={n!r} is invalid: expected at least one episode")
    if not 0 <= successes <= n:
        raise ValueError(f"successes={successes!r} is invalid: expected 0..{n}")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # The interval holds p: exactly 1 (0) at n (0) successes, which rounding would miss
    # (4/4 gave an upper bound of 0.9999999999999999, below the rate).
    lo = 0.0 if successes == 0 else min(p, max(0.0, centre - half))
    hi = 1.0 if successes == n else max(p, min(1.0, centre + half))
    return lo, hi


def episode_outcome(success: bool, physics_error: bool, depth_mm, control_timestep_s: float = 0.01,
                    window_s: float = JAM_WINDOW_S, progress_mm: float = JAM_PROGRESS_MM) -> str:
    """The outcome (one of :data:`OUTCOMES`) of an episode from its insertion depth per
    step (``depth_mm``: mm below the hole's top surface after each step, 0 while above)."""
    if success:
        return "success"
    if physics_error:
        return "physics_error"
    depth = np.asarray(depth_mm, dtype=float).reshape(-1)
    if depth.size == 0 or float(depth.max()) <= 0.0:
        return "not_engaged"
    if float(depth[-1]) <= 0.0:
        return "not_engaged"  # came out again and ended above the hole
    n = max(1, int(round(window_s / control_timestep_s)))
    before = depth[-1 - n] if depth.size > n else depth[0]
    return "jam" if float(depth[-1] - before) < progress_mm else "slow"


def insertion_time(success: bool, steps: int, control_timestep_s: float,
                   time_limit_s: Optional[float] = None) -> float:
    """Seconds to success, or the time limit for a failed episode (its own length when no
    limit is known)."""
    if success or time_limit_s is None:
        return round(steps * control_timestep_s, 9)
    return float(time_limit_s)


@dataclass
class EpisodeResult:
    success: bool
    duration_s: float          #: time to success, or the time limit if it failed
    max_penetration_um: float
    physics_error: bool
    final_depth_mm: float
    steps: int = 0             #: control steps the episode ran
    outcome: str = ""          #: one of :data:`OUTCOMES`
    max_depth_mm: float = 0.0
    max_wrist_force_n: Optional[float] = None
    max_contact_force_n: Optional[float] = None   #: ``None`` where the env has no physics
    trace: Optional[dict] = field(default=None, repr=False)  #: per-step arrays (TRACE_KEYS)
    #: a non-ideal cell's values of the episode by name (``peg_torchrl.envs.cell.EPISODE_FIELDS``)
    cell: Optional[dict] = None

    @property
    def jam(self) -> bool:
        return self.outcome == "jam"

    def to_dict(self) -> dict:
        out = asdict(self)
        out.pop("trace")
        return out


@dataclass
class Summary:
    n_episodes: int
    success_rate: float
    success_ci95: tuple
    insertion_time_mean_s: float     #: failures counted at the time limit
    insertion_time_median_s: float
    insertion_time_p90_s: float
    success_time_median_s: Optional[float]
    max_penetration_um: float
    physics_errors: int
    jam_rate: float = 0.0
    outcomes: dict = field(default_factory=dict)
    max_contact_force_n: Optional[float] = None
    max_wrist_force_n: Optional[float] = None
    episodes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)

    def line(self) -> str:
        lo, hi = self.success_ci95
        force = (f", max contact force {self.max_contact_force_n:.1f} N"
                 if self.max_contact_force_n is not None else "")
        return (
            f"success {self.success_rate * 100:.1f}% ({round(self.success_rate * self.n_episodes)}"
            f"/{self.n_episodes}, 95% CI {lo * 100:.1f}-{hi * 100:.1f}%), insertion time mean "
            f"{self.insertion_time_mean_s:.2f} s, median {self.insertion_time_median_s:.2f} s, "
            f"p90 {self.insertion_time_p90_s:.2f} s (failures counted at the time limit), "
            f"jam rate {self.jam_rate * 100:.1f}%{force}, "
            f"max penetration {self.max_penetration_um:.2f} um"
        )

    def markdown(self, title: str = "") -> str:
        """A short Markdown table of the summary."""
        lo, hi = self.success_ci95
        wins = round(self.success_rate * self.n_episodes)

        def num(value, fmt):
            return "n/a" if value is None else format(value, fmt)

        rows = [
            ("episodes", f"{self.n_episodes}"),
            ("success rate (Wilson 95 % CI)", f"{self.success_rate * 100:.1f} % ({wins}/{self.n_episodes}; "
                                              f"{lo * 100:.1f}–{hi * 100:.1f} %)"),
            ("insertion time mean / median / p90 (s, failures at the limit)",
             f"{self.insertion_time_mean_s:.2f} / {self.insertion_time_median_s:.2f} / "
             f"{self.insertion_time_p90_s:.2f}"),
            ("insertion time median of successes (s)", num(self.success_time_median_s, ".2f")),
            ("jam rate", f"{self.jam_rate * 100:.1f} %"),
            ("outcomes", ", ".join(f"{k} {v}" for k, v in self.outcomes.items() if v) or "n/a"),
            ("max contact force (N)", num(self.max_contact_force_n, ".1f")),
            ("max wrist force (N)", num(self.max_wrist_force_n, ".1f")),
            ("max penetration (µm)", f"{self.max_penetration_um:.2f}"),
            ("physics errors", f"{self.physics_errors}"),
        ]
        head = f"### {title}\n\n" if title else ""
        return head + "| metric | value |\n| --- | --- |\n" + "".join(f"| {k} | {v} |\n" for k, v in rows)


def _max_or_none(values) -> Optional[float]:
    values = [v for v in values if v is not None]
    return float(max(values)) if values else None


def summarize(results: list[EpisodeResult]) -> Summary:
    """Aggregate episodes (insertion times as recorded in ``duration_s``: failures at the
    time limit when :func:`run_episodes` knew it)."""
    n = len(results)
    if n == 0:
        raise ValueError("results=[] is invalid: expected at least one episode")
    wins = sum(r.success for r in results)
    times = np.array([r.duration_s for r in results])
    won = [r.duration_s for r in results if r.success]
    outcomes = {k: sum(r.outcome == k for r in results) for k in OUTCOMES}
    return Summary(
        n_episodes=n,
        success_rate=wins / n,
        success_ci95=wilson_interval(wins, n),
        insertion_time_mean_s=float(times.mean()),
        insertion_time_median_s=float(np.median(times)),
        insertion_time_p90_s=float(np.percentile(times, 90)),
        success_time_median_s=float(np.median(won)) if won else None,
        max_penetration_um=float(max(r.max_penetration_um for r in results)),
        physics_errors=sum(r.physics_error for r in results),
        jam_rate=outcomes["jam"] / n,
        outcomes=outcomes,
        max_contact_force_n=_max_or_none(r.max_contact_force_n for r in results),
        max_wrist_force_n=_max_or_none(r.max_wrist_force_n for r in results),
        episodes=[r.to_dict() for r in results],
    )


# --- the episode loop ------------------------------------------------------------------------


def contact_normal_force_n(physics) -> float:
    """Total normal force (N) of the active contacts of a dm_control/MuJoCo physics."""
    import mujoco

    model, data = physics.model.ptr, physics.data.ptr
    total, buf = 0.0, np.zeros(6)
    for i in range(data.ncon):
        if data.contact.efc_address[i] < 0:  # excluded contact: no force
            continue
        mujoco.mj_contactForce(model, data, i, buf)
        total += abs(buf[0])
    return total


def _contact_forces(env: EnvBase) -> Optional[Callable[[], np.ndarray]]:
    """The per-simulation contact normal forces (N) of a
    :class:`~peg_torchrl.envs.PegInHoleEnv` (through its transforms), or ``None`` for any
    other env (contact forces are then unknown)."""
    base = getattr(env, "base_env", env)
    sims = getattr(base, "simulations", None)
    return getattr(sims, "contact_normal_force_n", None)


def _task_times(env: EnvBase) -> tuple[Optional[float], Optional[float]]:
    config = getattr(getattr(env, "base_env", env), "config", None)
    episode = getattr(config, "episode", None)
    if episode is None:
        return None, None
    return episode.control_timestep_s, episode.time_limit_s


def run_episodes(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    n_episodes: int,
    control_timestep_s: Optional[float] = None,
    progress: Optional[Callable[[EpisodeResult], None]] = None,
    time_limit_s: Optional[float] = None,
    traces: int = 0,
    first_per_sim: bool = False,
) -> list[EpisodeResult]:
    """Run ``policy`` until ``n_episodes`` episodes have ended (batched envs run their
    simulations in parallel; episodes are returned in the order they end).

    ``control_timestep_s`` and ``time_limit_s`` default to the task's (for an env from
    :func:`~peg_torchrl.envs.make_env`); a failed episode counts ``time_limit_s``.
    ``traces``: keep per-step arrays (:data:`TRACE_KEYS`) in :attr:`EpisodeResult.trace`
    for the first ``traces`` episodes to *start* (simulation 0, 1, ... of a batch first),
    so the traced episodes are not biased towards the short ones.

    ``first_per_sim``: keep only the first episode of simulations ``0 .. n_episodes - 1``
    of a batched env (the episodes that start at the reset, on the starts its seeds give),
    returned in simulation order; the loop ends when the slowest of them ends."""
    if n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes!r} is invalid: expected >= 1")
    task_dt, task_limit = _task_times(env)
    dt = control_timestep_s if control_timestep_s is not None else (task_dt or 0.01)
    limit = time_limit_s if time_limit_s is not None else task_limit
    contact_forces = _contact_forces(env)
    results: list[EpisodeResult] = []
    td = env.reset()
    batch = td.batch_size
    n_sims = int(np.prod(batch)) if len(batch) else 1
    max_pen, max_wrist = np.zeros(n_sims), np.zeros(n_sims)
    max_force = np.zeros(n_sims)
    depth_hist: list[list[float]] = [[] for _ in range(n_sims)]
    trace_rows: list[list] = [[] for _ in range(n_sims)]
    tracing = [i < traces for i in range(n_sims)]   # does sim i's current episode keep a trace
    started_traces = sum(tracing)
    has_wrench = "wrench" in td.keys()
    has_cell = "cell" in td.keys()
    if first_per_sim and n_episodes > n_sims:
        raise ValueError(f"n_episodes={n_episodes} is invalid with first_per_sim: expected at most the "
                         f"{n_sims} simulations of the env")
    first: dict[int, EpisodeResult] = {}   # first_per_sim: sim -> its first episode

    def finished() -> bool:
        return len(first) >= n_episodes if first_per_sim else len(results) >= n_episodes

    def flat(t, key):
        return t[key].reshape(n_sims, -1).numpy()

    with torch.no_grad():
        while not finished():
            if first_per_sim:  # step only the simulations still in their first episode
                running = torch.tensor([i < n_episodes and i not in first for i in range(n_sims)])
                td.set("_step", running.reshape(batch))
            td = policy(td)
            td = env.step(td)
            nxt = td["next"]
            if contact_forces is not None:
                max_force = np.maximum(max_force, contact_forces())
            pen = flat(nxt, "penetration_um")[:, 0]
            max_pen = np.maximum(max_pen, pen)
            depth = flat(nxt, "depth")[:, 0]
            if has_wrench:
                wrench = flat(nxt, "wrench")
                max_wrist = np.maximum(max_wrist, np.linalg.norm(wrench[:, :3], axis=1))
            keep = any(tracing)
            if keep:
                pose, cmd = flat(nxt, "pose"), flat(nxt, "commanded_wrench")
                wrench_rows = flat(nxt, "wrench") if has_wrench else np.full((n_sims, 6), np.nan)
                action = td["action"].reshape(n_sims, -1)
                index = action.argmax(-1).numpy() if action.shape[-1] > 1 else np.full(n_sims, -1)
            for i in range(n_sims):
                depth_hist[i].append(float(depth[i]))
                if tracing[i]:
                    trace_rows[i].append((pose[i], wrench_rows[i], cmd[i], float(depth[i]), int(index[i])))
            done = flat(nxt, "done")[:, 0]
            for i in np.flatnonzero(done):
                steps = int(flat(nxt, "step_count")[i, 0]) if "step_count" in nxt.keys() \
                    else len(depth_hist[i])
                success = bool(flat(nxt, "terminated")[i, 0])
                physics_error = bool(flat(nxt, "physics_error")[i, 0] > 0)
                trace = None
                if tracing[i] and trace_rows[i]:
                    rows = trace_rows[i]
                    trace = {"t": np.arange(1, len(rows) + 1) * dt,
                             "pose": np.stack([r[0] for r in rows]),
                             "wrench": np.stack([r[1] for r in rows]),
                             "commanded_wrench": np.stack([r[2] for r in rows]),
                             "depth": np.array([r[3] for r in rows]),
                             "action": np.array([r[4] for r in rows])}
                result = EpisodeResult(
                    success=success,
                    duration_s=insertion_time(success, steps, dt, limit),
                    max_penetration_um=float(max_pen[i]),
                    physics_error=physics_error,
                    final_depth_mm=float(depth[i]),
                    steps=steps,
                    outcome=episode_outcome(success, physics_error, depth_hist[i], dt),
                    max_depth_mm=float(max(depth_hist[i])),
                    max_wrist_force_n=float(max_wrist[i]) if has_wrench else None,
                    max_contact_force_n=float(max_force[i]) if contact_forces is not None else None,
                    trace=trace,
                    cell=dict(zip(EPISODE_FIELDS, flat(nxt, "cell")[i].tolist())) if has_cell else None,
                )
                max_pen[i] = max_wrist[i] = max_force[i] = 0.0
                depth_hist[i], trace_rows[i] = [], []
                tracing[i] = started_traces < traces   # the episode that starts next on sim i
                started_traces += tracing[i]
                if first_per_sim:
                    if i < n_episodes and i not in first:
                        first[i] = result
                        if progress is not None:
                            progress(result)
                elif len(results) < n_episodes:
                    results.append(result)
                    if progress is not None:
                        progress(result)
            if finished():
                break
            td = step_mdp(td, keep_other=True)
            if done.any():
                td = env.maybe_reset(td)
    return [first[i] for i in range(n_episodes)] if first_per_sim else results


def evaluate_policy(env, policy, n_episodes: int, seed: int = 0, traces: int = 0,
                    progress=None) -> tuple[Summary, list]:
    """``n_episodes`` episodes of ``policy``: episode ``j`` on the start (and wiggle stream)
    of an env seeded ``seed + j``, so every policy, and every ``num_envs``, sees the same
    starts. A batched simulated env runs ``num_envs`` of them at once, each simulation's
    first episode only (no bias towards short episodes). Actions are sampled from torch's
    generator seeded ``seed`` (forked: the caller's stream is untouched). Returns
    ``(summary, episodes)`` in start order; the first ``traces`` episodes carry traces."""
    base = getattr(env, "base_env", env)
    n_sims = int(np.prod(env.batch_size)) if len(env.batch_size) else 1
    results = []
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        if n_sims > 1 and hasattr(base, "seed_simulations"):
            for first in range(0, n_episodes, n_sims):
                k = min(n_sims, n_episodes - first)
                base.seed_simulations([seed + first + i for i in range(n_sims)])
                results += run_episodes(env, policy, k, progress=progress, first_per_sim=True,
                                        traces=min(k, max(0, traces - first)))
        else:
            if n_sims > 1:
                raise ValueError(f"env has {n_sims} simulations but no seed_simulations(): evaluate "
                                 "on an unbatched env or the simulated task's env")
            for j in range(n_episodes):
                env.set_seed(seed + j)
                results += run_episodes(env, policy, 1, progress=progress, traces=int(j < traces))
    return summarize(results), results
