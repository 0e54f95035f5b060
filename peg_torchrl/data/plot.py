"""Plot a recorded episode like the paper's Fig. 6.

Left column: the commanded wrench u_fx, u_fy, u_fz (N), u_frx, u_fry, u_frz (N·m) and the
peg height p_z (mm); right column: roll r_x and pitch r_y (deg) and the measured F_x, F_y,
F_z (N), M_x, M_y (N·m); bottom: the action label over time.

Command line: ``python -m peg_torchrl.data.plot DATASET [--episode K] [--out FILE.png]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Optional

import numpy as np

from peg_torchrl.data.load import Demos, read_demos

#: (title, field, column, unit) per panel, in the order of the paper's Fig. 6.
PANELS = (
    ("u_fx", "command", 0, "N"), ("u_fy", "command", 1, "N"), ("u_fz", "command", 2, "N"),
    ("u_frx", "command", 3, "N·m"), ("u_fry", "command", 4, "N·m"), ("u_frz", "command", 5, "N·m"),
    ("p_z", "pose", 2, "mm"), ("r_x", "pose", 3, "deg"), ("r_y", "pose", 4, "deg"),
    ("F_x", "wrench", 0, "N"), ("F_y", "wrench", 1, "N"), ("F_z", "wrench", 2, "N"),
    ("M_x", "wrench", 3, "N·m"), ("M_y", "wrench", 4, "N·m"),
)
ACTION_NAMES = ("push+wiggle", "push", "wiggle", "neither")


def plot_episode(source, episode: int = -1, out=None, title: Optional[str] = None) -> Path:
    """Draw episode ``episode`` (negative: from the end) of a dataset (a path or
    :class:`~peg_torchrl.data.load.Demos`) to the PNG ``out`` (default
    ``<dataset>/episode_<k>.png``). Returns the PNG's path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    demos = source if isinstance(source, Demos) else read_demos(source)
    n = demos.n_episodes
    if not -n <= episode < n:
        raise IndexError(f"episode={episode} is invalid: {demos.path} holds {n} episodes")
    index = episode % n
    steps = demos.episode(index)
    record = demos.meta["episodes"][index]
    dt = demos.meta["control_timestep_s"]
    t = np.arange(steps.batch_size[0]) * dt
    out = Path(out) if out is not None else Path(demos.path) / f"episode_{index}.png"

    fig = Figure(figsize=(12, 15), constrained_layout=True)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(8, 2)
    first = None
    for i, (name, key, col, unit) in enumerate(PANELS):
        ax = fig.add_subplot(grid[i % 7, i // 7], sharex=first)
        first = first or ax
        # Commands are those of step t; measurements are read after it ("next").
        values = steps.get(key if key == "command" else ("next", key))[:, col].numpy()
        ax.plot(t, values, lw=0.8)
        ax.set_ylabel(f"{name} ({unit})")
        ax.grid(alpha=0.3)
    ax = fig.add_subplot(grid[7, :], sharex=first)
    ax.step(t, steps.get("action").argmax(-1).numpy(), where="post", lw=0.8)
    ax.set_yticks(range(4), [f"{i} {a}" for i, a in enumerate(ACTION_NAMES)])
    ax.set_xlabel("time (s)")
    ax.grid(alpha=0.3)
    outcome = (f"success in {record['insertion_time_s']:.2f} s" if record.get("success")
               else f"no success, {t[-1] + dt:.2f} s")
    fig.suptitle(title or f"{demos.meta['source']} episode {index} of {Path(demos.path).name} "
                 f"({demos.meta['clearance_um']:g} µm clearance, {outcome})")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    fig.savefig(tmp, format="png", dpi=90)
    tmp.replace(out)
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Plot a recorded episode like the paper's Fig. 6")
    parser.add_argument("dataset", help="dataset directory (written by peg-collect)")
    parser.add_argument("--episode", type=int, default=-1, help="episode index (default: the last)")
    parser.add_argument("--out", default=None, help="PNG file (default: DATASET/episode_K.png)")
    args = parser.parse_args(argv)
    print(plot_episode(args.dataset, args.episode, args.out))


if __name__ == "__main__":
    main()
