"""Episode statistics: success rate with a Wilson interval and insertion times."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Optional

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase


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
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass
class EpisodeResult:
    success: bool
    duration_s: float          #: time to success, or the episode length if it failed
    max_penetration_um: float
    physics_error: bool
    final_depth_mm: float


@dataclass
class Summary:
    n_episodes: int
    success_rate: float
    success_ci95: tuple
    insertion_time_mean_s: float     #: failures counted at their full episode length
    insertion_time_median_s: float
    insertion_time_p90_s: float
    success_time_median_s: Optional[float]
    max_penetration_um: float
    physics_errors: int
    episodes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)

    def line(self) -> str:
        lo, hi = self.success_ci95
        return (
            f"success {self.success_rate * 100:.1f}% ({round(self.success_rate * self.n_episodes)}"
            f"/{self.n_episodes}, 95% CI {lo * 100:.1f}-{hi * 100:.1f}%), insertion time mean "
            f"{self.insertion_time_mean_s:.2f} s, median {self.insertion_time_median_s:.2f} s, "
            f"p90 {self.insertion_time_p90_s:.2f} s (failures counted at the time limit), "
            f"max penetration {self.max_penetration_um:.2f} um"
        )


def summarize(results: list[EpisodeResult]) -> Summary:
    n = len(results)
    wins = sum(r.success for r in results)
    times = np.array([r.duration_s for r in results])
    won = [r.duration_s for r in results if r.success]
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
        episodes=[asdict(r) for r in results],
    )


def run_episodes(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    n_episodes: int,
    control_timestep_s: float = 0.01,
    progress: Optional[Callable[[EpisodeResult], None]] = None,
) -> list[EpisodeResult]:
    """Run ``policy`` until ``n_episodes`` episodes have ended (batched envs run their
    simulations in parallel; episodes are returned in the order they end)."""
    if n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes!r} is invalid: expected >= 1")
    results: list[EpisodeResult] = []
    td = env.reset()
    batch = td.batch_size
    n_sims = int(np.prod(batch)) if len(batch) else 1
    max_pen = np.zeros(n_sims)
    with torch.no_grad():
        while len(results) < n_episodes:
            td = policy(td)
            td, td_next = env.step_and_maybe_reset(td)
            nxt = td["next"]
            pen = nxt["penetration_um"].reshape(n_sims).numpy()
            max_pen = np.maximum(max_pen, pen)
            done = nxt["done"].reshape(n_sims).numpy()
            for i in np.flatnonzero(done):
                steps = int(nxt["step_count"].reshape(n_sims)[i])
                result = EpisodeResult(
                    success=bool(nxt["terminated"].reshape(n_sims)[i]),
                    duration_s=steps * control_timestep_s,
                    max_penetration_um=float(max_pen[i]),
                    physics_error=bool(nxt["physics_error"].reshape(n_sims)[i] > 0),
                    final_depth_mm=float(nxt["depth"].reshape(n_sims)[i]),
                )
                max_pen[i] = 0.0
                if len(results) < n_episodes:
                    results.append(result)
                    if progress is not None:
                        progress(result)
            td = td_next
    return results
