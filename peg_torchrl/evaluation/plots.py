"""The paper's figures as PNGs (matplotlib with the Agg backend).

- :func:`plot_traces` (Fig. 7): p_z, roll and pitch over time for a few episodes.
- :func:`plot_training` (Fig. 8): generator reward, discriminator loss and the 5-episode
  mean insertion time per training episode, from a ``peg-train`` run dir.
- :func:`plot_untrained_vs_trained` (Fig. 9): success rate (Wilson 95 % interval) and
  insertion times of an untrained and a trained policy on the same starts, and the action
  each chose over one episode.

Each takes plain data (episode results with traces, a run dir) and returns the PNG path.
Command line (Fig. 8 of a run dir): ``python -m peg_torchrl.evaluation.plots RUN_DIR [--out F.png]``.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np

from peg_torchrl.evaluation.metrics import EpisodeResult, summarize

ACTION_NAMES = ("0 push+wiggle", "1 push", "2 wiggle", "3 neither")
DPI = 100


class PlotDataError(ValueError):
    """The data a figure needs is missing (names the file or key)."""


def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, constrained_layout=True)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, out) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    fig.savefig(tmp, format="png", dpi=DPI)
    os.replace(tmp, out)
    return out


# --- Fig. 7 -------------------------------------------------------------------------------------


def plot_traces(episodes: list[EpisodeResult], out, title: str = "") -> Path:
    """Fig. 7: p_z (mm), roll r_x and pitch r_y (deg) against time (s) for each episode
    (those with a :attr:`~EpisodeResult.trace`; the paper shows 5)."""
    traced = [e for e in episodes if e.trace is not None]
    if not traced:
        raise PlotDataError("plot_traces needs episodes with traces: run_episodes(..., traces=5)")
    fig = _figure((8, 7.5))
    axes = fig.subplots(3, 1, sharex=True)
    for k, ep in enumerate(traced):
        tr = ep.trace
        outcome = f"{ep.duration_s:.1f} s" if ep.success else ep.outcome.replace("_", " ")
        for ax, col in zip(axes, (2, 3, 4)):
            ax.plot(tr["t"], tr["pose"][:, col], lw=0.9, label=f"episode {k + 1} ({outcome})")
    for ax, label in zip(axes, ("p_z (mm)", "roll r_x (deg)", "pitch r_y (deg)")):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title or f"peg pose over {len(traced)} episodes")
    return _save(fig, out)


# --- Fig. 8 -------------------------------------------------------------------------------------


def _read_scalar_csv(path: Path) -> dict[int, float]:
    rows = {}
    with open(path, newline="") as f:
        for row in csv.reader(f):
            if len(row) >= 2:
                rows[int(float(row[0]))] = float(row[1])
    return rows


def training_curves(run_dir) -> dict[str, dict[int, float]]:
    """Per training episode (step) of a ``peg-train`` run dir: ``generator_reward``,
    ``loss_discriminator``, ``insertion_time_s`` and ``insertion_time_ma5_s``.

    Read from the torchrl CSVLogger's ``logs/<algo>/scalars/<key>.csv`` (``logger=csv``),
    else from ``metrics.jsonl`` (written whatever the logger)."""
    run_dir = Path(run_dir)
    keys = ("generator_reward", "loss_discriminator", "insertion_time_s", "insertion_time_ma5_s",
            "success", "eval_success_rate")
    curves: dict[str, dict[int, float]] = {}
    for key in keys:
        files = sorted(run_dir.glob(f"logs/*/scalars/{key}.csv"))
        if files:
            curves[key] = _read_scalar_csv(files[0])
    if not curves and (run_dir / "metrics.jsonl").is_file():
        for line in (run_dir / "metrics.jsonl").read_text().splitlines():
            if not line.strip():
                continue
            row = json.loads(line)
            for key in keys:
                value = row.get(key)
                if isinstance(value, (int, float)) and math.isfinite(value):
                    curves.setdefault(key, {})[int(row["step"])] = float(value)
    if not curves:
        raise PlotDataError(f"{run_dir}: no training metrics (expected logs/<algo>/scalars/*.csv "
                            "or metrics.jsonl of a peg-train run)")
    return curves


def plot_training(run_dir, out=None, title: str = "") -> Path:
    """Fig. 8 of a GAIL run dir: generator reward (discriminator reward summed over the
    episode), discriminator loss and the 5-episode mean insertion time per training episode.
    Panels without data (a BC or PPO run has no discriminator) are left out."""
    run_dir = Path(run_dir)
    curves = training_curves(run_dir)
    panels = [(k, label) for k, label in (
        ("generator_reward", "generator reward\n(sum per episode)"),
        ("loss_discriminator", "discriminator loss"),
        ("insertion_time_ma5_s", "insertion time (s),\n5-episode mean")) if curves.get(k)]
    if not panels:
        raise PlotDataError(f"{run_dir}: none of generator_reward, loss_discriminator, insertion_time_ma5_s "
                            "was logged")
    fig = _figure((7.5, 2.4 * len(panels) + 0.6))
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
    for ax, (key, label) in zip(axes, panels):
        steps = sorted(curves[key])
        raw_too = key == "insertion_time_ma5_s" and bool(curves.get("insertion_time_s"))
        ax.plot(steps, [curves[key][s] for s in steps], "-o", ms=3,
                label="5-episode mean" if raw_too else None)
        if raw_too:
            raw = sorted(curves["insertion_time_s"])
            ax.plot(raw, [curves["insertion_time_s"][s] for s in raw], ".", ms=4, alpha=0.5,
                    label="per episode")
            ax.legend(fontsize=8)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(alpha=0.3)
    from matplotlib.ticker import MaxNLocator

    axes[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[-1].set_xlabel("training episode")
    fig.suptitle(title or f"training: {run_dir.name}")
    return _save(fig, out if out is not None else run_dir / "fig8_training.png")


# --- Fig. 9 -------------------------------------------------------------------------------------


def plot_untrained_vs_trained(untrained: list[EpisodeResult], trained: list[EpisodeResult], out,
                              control_timestep_s: float = 0.01, title: str = "") -> Path:
    """Fig. 9: (top) success rate with its Wilson 95 % interval and the insertion times
    (failures at the time limit) of the untrained and the trained policy; (bottom) the
    action each chose over its first traced episode."""
    for name, eps in (("untrained", untrained), ("trained", trained)):
        if not eps:
            raise PlotDataError(f"plot_untrained_vs_trained needs episodes of the {name} policy")
        if not any(e.trace is not None for e in eps):
            raise PlotDataError(f"the {name} episodes carry no trace: run_episodes(..., traces=1)")
    fig = _figure((10, 7))
    grid = fig.add_gridspec(3, 2)
    ax_s, ax_t = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])
    names = ("untrained", "trained")
    for x, eps in enumerate((untrained, trained)):
        s = summarize(eps)
        lo, hi = s.success_ci95
        rate = s.success_rate * 100
        ax_s.bar(x, rate, color=f"C{x}", alpha=0.8)
        ax_s.errorbar(x, rate, yerr=[[max(0.0, rate - lo * 100)], [max(0.0, hi * 100 - rate)]], color="k",
                      capsize=5)
        times = [e.duration_s for e in eps]
        ax_t.boxplot(times, positions=[x], widths=0.5)
        jitter = np.linspace(-0.15, 0.15, len(times))
        ax_t.plot(np.full(len(times), x) + jitter, times, ".", color=f"C{x}", ms=4)
    for ax in (ax_s, ax_t):
        ax.set_xticks([0, 1], [f"{n}\n(n={len(e)})" for n, e in zip(names, (untrained, trained))])
        ax.grid(alpha=0.3, axis="y")
    ax_s.set_ylabel("success rate (%),\nWilson 95 % CI")
    ax_s.set_ylim(0, 105)
    ax_t.set_ylabel("insertion time (s),\nfailures at the limit")
    for row, (name, eps) in enumerate(zip(names, (untrained, trained)), start=1):
        ax = fig.add_subplot(grid[row, :])
        ep = next(e for e in eps if e.trace is not None)
        t = np.arange(len(ep.trace["action"])) * control_timestep_s
        ax.step(t, ep.trace["action"], where="post", lw=0.8, color=f"C{row - 1}")
        ax.set_yticks(range(4), ACTION_NAMES)
        ax.set_ylim(-0.5, 3.5)
        outcome = f"success in {ep.duration_s:.2f} s" if ep.success else ep.outcome.replace("_", " ")
        ax.set_title(f"{name} policy: actions over its first episode ({outcome})", fontsize=10)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    fig.suptitle(title or "untrained vs trained policy on the same starts")
    return _save(fig, out)


def image_size(path) -> tuple[int, int]:
    """``(width, height)`` in pixels of a PNG (read from its header)."""
    with open(path, "rb") as f:
        head = f.read(24)
    if head[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path} is not a PNG file")
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def main(argv=None) -> int:
    import argparse
    import sys

    parser = argparse.ArgumentParser(description="Fig. 8 (generator reward, discriminator loss, "
                                     "5-episode mean insertion time) of a peg-train run dir")
    parser.add_argument("run_dir")
    parser.add_argument("--out", default=None, help="PNG file (default RUN_DIR/fig8_training.png)")
    args = parser.parse_args(argv)
    try:
        print(plot_training(args.run_dir, args.out))
    except PlotDataError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


__all__ = ["PlotDataError", "image_size", "plot_traces", "plot_training", "plot_untrained_vs_trained",
           "training_curves"]


if __name__ == "__main__":
    raise SystemExit(main())
