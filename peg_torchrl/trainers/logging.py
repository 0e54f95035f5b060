"""Logging: a torchrl logger by config (CSV, TensorBoard, W&B), the run's metric history
as ``metrics.jsonl`` and learning-curve plots."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Optional

from omegaconf import DictConfig

_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}


def make_logger(cfg: DictConfig, log_dir, exp_name: str):
    """The torchrl logger of ``cfg`` (``backend`` csv|tensorboard|wandb) writing under
    ``log_dir``. W&B runs offline unless ``offline=false``. A missing package is a clear
    ``ImportError`` naming what to install."""
    from torchrl.record.loggers import CSVLogger, TensorboardLogger, WandbLogger

    log_dir = str(log_dir)
    backend = cfg.backend
    try:
        if backend == "csv":
            return CSVLogger(exp_name, log_dir=log_dir)
        if backend == "tensorboard":
            return TensorboardLogger(exp_name, log_dir=log_dir)
        if backend == "wandb":
            return WandbLogger(exp_name, save_dir=log_dir, project=cfg.project, offline=cfg.offline)
    except ImportError as exc:
        raise ImportError(f"logger={backend} needs the {_PACKAGES[backend]!r} package (pip install "
                          f"{_PACKAGES[backend]}), or use logger=csv: {exc}") from exc
    raise ValueError(f"logger.backend={backend!r} is invalid: expected csv, tensorboard or wandb")


def trim_csv_scalars(log_dir, last_step: int) -> None:
    """Drop rows after ``last_step`` from CSVLogger scalar files under ``log_dir`` (rows a
    killed run logged after its last checkpoint), so a resumed run does not repeat them."""
    for path in Path(log_dir).rglob("scalars/*.csv"):
        rows = [r for r in path.read_text().splitlines() if r and int(float(r.split(",")[0])) <= last_step]
        tmp = path.with_suffix(".csv.tmp")
        tmp.write_text("".join(r + "\n" for r in rows))
        os.replace(tmp, path)


def write_history(path, history: list[dict]) -> None:
    """The per-iteration metrics as JSON lines, written atomically."""
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(json.dumps(row) + "\n" for row in history))
    os.replace(tmp, path)


def moving_average(values: list[float], n: int = 5) -> list[float]:
    """Mean of the last ``n`` values at each position (fewer at the start)."""
    return [sum(values[max(0, i - n + 1):i + 1]) / len(values[max(0, i - n + 1):i + 1])
            for i in range(len(values))]


def plot_learning_curves(history: list[dict], out, title: str = "") -> Optional[Path]:
    """Insertion time per training episode with its 5-episode moving average (the paper's
    plot), generator (discriminator) reward, discriminator loss and evaluation success, as
    a PNG (``None`` when the history holds none of them); whole episodes on the x axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    episodes = [e for row in history for e in row.get("episodes", [])]
    panels = [("insertion time (s)", None), ("generator reward (sum per episode)", "generator_reward"),
              ("discriminator loss", "loss_discriminator"), ("eval success rate", "eval_success_rate"),
              ("BC loss", "loss_bc")]
    panels = [p for p in panels if p[1] is None and episodes
              or p[1] is not None and any(_finite(r.get(p[1])) for r in history)]
    if not panels:
        return None
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.4 * len(panels)), sharex=False, squeeze=False)
    for ax, (label, key) in zip(axes[:, 0], panels):
        if key is None:
            times = [e["insertion_time_s"] for e in episodes]
            x = list(range(1, len(times) + 1))
            ax.plot(x, times, "o", ms=3, label="per episode")
            ax.plot(x, moving_average(times), "-", label="5-episode moving average")
            ax.set_xlabel("training episode")
            ax.legend(fontsize=8)
        else:
            rows = [r for r in history if _finite(r.get(key))]
            ax.plot([r["step"] for r in rows], [r[key] for r in rows], "-o", ms=3)
            ax.set_xlabel("training episode" if "loss_bc" != key else "epoch")
        ax.set_ylabel(label, fontsize=8)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    if title:
        axes[0, 0].set_title(title)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)
