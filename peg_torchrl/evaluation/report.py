"""Aggregate a ``peg-train`` multirun directory (``peg-train -m ...``, any launcher) into
one table and one learning-curve plot: runs grouped by their overrides without ``seed``,
each metric as the mean over seeds with a 95 % Student-t interval.

Each job dir ``<sweep>/<n>/`` is **finished** (``metrics.json``), **incomplete** (training
metrics or checkpoints but no ``metrics.json``: still running, or killed), **failed** (its
log holds a traceback, or nothing was written) or **missing** (a job of the sweep's
overrides, from ``multirun.yaml``, with no dir). The report names every run that is not
finished and aggregates the finished ones; it never fails on a partial sweep.

Command line: ``peg-report SWEEP_DIR`` (or ``peg-eval sweep=SWEEP_DIR``).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

#: Overrides that do not define a sweep cell (seeds are aggregated over).
IGNORED_KEYS = ("seed", "progress", "plots", "threads", "resume", "resume_force")
#: Final metrics of a finished run: (column, path in metrics.json, format).
COLUMNS = (
    ("success rate", ("eval", "success_rate"), "pct"),
    ("insertion time mean (s)", ("eval", "insertion_time_mean_s"), ".2f"),
    ("jam rate", ("eval", "jam_rate"), "pct"),
    ("last 5-episode mean insertion time (s)", ("last", "insertion_time_ma5_s"), ".2f"),
    ("train time (s)", ("train_wall_s",), ".0f"),
)

#: The range a metric can take (``None``: unbounded on that side): its interval is clipped to
#: it (a rate never below 0 % or above 100 %, a time never below 0 s).
RANGES = {"success rate": (0.0, 1.0), "jam rate": (0.0, 1.0), "success": (0.0, 1.0),
          "insertion time mean (s)": (0.0, None), "last 5-episode mean insertion time (s)": (0.0, None),
          "train time (s)": (0.0, None), "insertion_time_ma5_s": (0.0, None), "insertion_time_s": (0.0, None),
          "loss_discriminator": (0.0, None)}


class SweepError(ValueError):
    """The directory is not a multirun directory at all."""


def mean_ci95(values, bounds: tuple = (None, None)) -> tuple[float, Optional[float], Optional[float]]:
    """``(mean, low, high)``: the mean and its 95 % Student-t interval (``None`` bounds
    for fewer than 2 values), clipped to ``bounds`` (the metric's own range)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return math.nan, None, None
    mean = float(v.mean())
    if v.size < 2:
        return mean, None, None
    from scipy.stats import t

    half = float(t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))
    low, high = mean - half, mean + half
    if bounds[0] is not None:
        low = max(low, bounds[0])
    if bounds[1] is not None:
        high = min(high, bounds[1])
    return mean, low, high


@dataclass
class RunRecord:
    job: int
    path: str
    status: str                       #: finished | incomplete | failed | missing
    overrides: list = field(default_factory=list)
    cell: str = ""
    seed: Optional[int] = None
    reason: str = ""
    metrics: dict = field(default_factory=dict)
    curve: dict = field(default_factory=dict)    #: step -> value of the plotted metric


@dataclass
class SweepReport:
    sweep_dir: str
    runs: list
    cells: list                       #: per cell: name, n, finished, and mean/CI per column
    curve: str
    common: list = field(default_factory=list)   #: overrides shared by all runs
    table_path: Optional[str] = None
    plot_path: Optional[str] = None
    json_path: Optional[str] = None

    @property
    def finished(self) -> bool:
        return bool(self.runs) and all(r.status == "finished" for r in self.runs)

    def problems(self) -> list[RunRecord]:
        return [r for r in self.runs if r.status != "finished"]

    def to_dict(self) -> dict:
        return {"sweep_dir": self.sweep_dir, "curve": self.curve, "finished": self.finished,
                "common_overrides": self.common,
                "cells": self.cells, "runs": [asdict(r) for r in self.runs], "table": self.table_path,
                "plot": self.plot_path, "json": self.json_path}


def _split(override: str) -> tuple[str, str]:
    key, _, value = override.partition("=")
    return key.lstrip("+~"), value


def _cell_of(overrides: list[str]) -> tuple[str, Optional[int]]:
    kept, seed = [], None
    for o in overrides:
        key, value = _split(o)
        if key == "seed":
            try:
                seed = int(value)
            except ValueError:
                seed = None
        if key in IGNORED_KEYS or key.startswith("hydra"):
            continue
        kept.append(f"{key}={value}")
    return " ".join(kept) or "(defaults)", seed


def expected_jobs(sweep_dir: Path) -> Optional[list[list[str]]]:
    """The jobs of the sweep's basic-sweeper overrides (``multirun.yaml``): one list of
    overrides per job in launch order, or ``None`` when it cannot be known (no
    ``multirun.yaml``, or sweep syntax other than comma lists)."""
    path = sweep_dir / "multirun.yaml"
    if not path.is_file():
        return None
    from omegaconf import OmegaConf

    try:
        cfg = OmegaConf.load(path)
        task = list(cfg.hydra.overrides.task)
        sweeper = str(cfg.hydra.sweeper.get("_target_", ""))
    except Exception:
        return None
    if "BasicSweeper" not in sweeper:
        return None
    lists = []
    for o in task:
        key, value = _split(o)
        if re.search(r"\b(range|choice|interval|glob|tag)\(", value):
            return None
        parts = _split_commas(value)
        lists.append([f"{key}={p}" for p in parts])
    return [list(job) for job in itertools.product(*lists)]


def _split_commas(value: str) -> list[str]:
    """``a,b,[c,d]`` -> ``["a", "b", "[c,d]"]`` (commas inside brackets or quotes kept)."""
    out, depth, quote, cur = [], 0, None, ""
    for ch in value:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur)
            cur = ""
            continue
        cur += ch
    out.append(cur)
    return out


def _job_dirs(sweep_dir: Path) -> dict[int, Path]:
    return {int(p.name): p for p in sweep_dir.iterdir() if p.is_dir() and p.name.isdigit()}


def _read_overrides(job_dir: Path) -> Optional[list[str]]:
    path = job_dir / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return None
    from omegaconf import OmegaConf

    try:
        return [str(o) for o in OmegaConf.load(path)]
    except Exception:
        return None


def _failure_reason(job_dir: Path) -> Optional[str]:
    for log in sorted(job_dir.glob("*.log")) + sorted(job_dir.glob(".submitit/*/*.err")) + \
            sorted(job_dir.parent.glob(".submitit/*/*.err")):
        try:
            text = log.read_text(errors="replace")
        except OSError:
            continue
        if "Traceback" in text or "Error executing job" in text:
            lines = [ln for ln in text.strip().splitlines() if ln.strip()]
            return f"{log.name}: {lines[-1].strip()[:200]}" if lines else log.name
    return None


def _history(job_dir: Path) -> list[dict]:
    path = job_dir / "metrics.jsonl"
    rows = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                break  # a torn last line of a killed run
    return rows


def _get(data: dict, path: tuple):
    for key in path:
        if not isinstance(data, dict) or key not in data:
            return None
        data = data[key]
    return data if isinstance(data, (int, float)) and not isinstance(data, bool) else None


def collect_runs(sweep_dir, curve: str = "insertion_time_ma5_s") -> list[RunRecord]:
    """Every job of the sweep with its status, overrides, final metrics and curve."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise SweepError(f"sweep={str(sweep_dir)!r} is not a directory: expected a multirun dir "
                         "(outputs/multirun/train/<date>)")
    dirs = _job_dirs(sweep_dir)
    expected = expected_jobs(sweep_dir)
    if not dirs and expected is None:
        raise SweepError(f"sweep={str(sweep_dir)!r} is not a multirun dir: expected multirun.yaml and "
                         "numbered job dirs (0/, 1/, ...) written by peg-train -m")
    n_jobs = max(len(expected) if expected else 0, (max(dirs) + 1) if dirs else 0)
    runs = []
    for job in range(n_jobs):
        job_dir = dirs.get(job)
        planned = expected[job] if expected and job < len(expected) else None
        if job_dir is None:
            overrides = planned or []
            cell, seed = _cell_of(overrides)
            runs.append(RunRecord(job, str(sweep_dir / str(job)), "missing", overrides, cell, seed,
                                  "no job dir: the job was never launched or its dir was removed"))
            continue
        overrides = _read_overrides(job_dir) or planned or []
        cell, seed = _cell_of(overrides)
        record = RunRecord(job, str(job_dir), "finished", overrides, cell, seed)
        history = _history(job_dir)
        record.curve = {int(r["step"]): float(r[curve]) for r in history
                        if isinstance(r.get(curve), (int, float)) and math.isfinite(r[curve])}
        metrics_path = job_dir / "metrics.json"
        data = None
        if metrics_path.is_file():
            try:
                data = json.loads(metrics_path.read_text())
            except (json.JSONDecodeError, OSError) as exc:
                record.status, record.reason = "failed", f"metrics.json unreadable ({exc})"
        if data is not None:
            last = history[-1] if history else (data.get("history") or [{}])[-1]
            data = {**data, "last": last}
            record.metrics = {name: _get(data, path) for name, path, _ in COLUMNS}
        elif record.status == "finished":
            reason = _failure_reason(job_dir)
            has_progress = bool(history) or any((job_dir / "checkpoints").glob("ckpt_*.pt"))
            if reason:
                record.status, record.reason = "failed", reason
            elif has_progress:
                done = history[-1]["step"] if history else "?"
                record.status = "incomplete"
                record.reason = (f"no metrics.json: stopped (or still running) after {done} training "
                                 "episodes/epochs")
            else:
                record.status, record.reason = "failed", "nothing written (no metrics, no checkpoint)"
        runs.append(record)
    return runs


def _label_cells(runs: list[RunRecord]) -> list[str]:
    """Name each run's cell by the overrides that vary across the sweep (seed excluded);
    returns the overrides common to all runs."""
    parsed = [dict(_split(o) for o in r.cell.split(" ") if "=" in o) for r in runs]
    keys = list(dict.fromkeys(k for p in parsed for k in p))
    varying = [k for k in keys if len({p.get(k) for p in parsed}) > 1]
    for r, p in zip(runs, parsed):
        r.cell = " ".join(f"{k}={p[k]}" for k in varying if k in p) or "(all runs)"
    return [f"{k}={parsed[0][k]}" for k in keys if k not in varying and k in parsed[0]] if parsed else []


def aggregate(runs: list[RunRecord]) -> list[dict]:
    """Per cell (in order of first appearance): runs, finished runs, seeds and for each
    column of :data:`COLUMNS` the mean with its 95 % interval over the finished runs."""
    cells: dict[str, list[RunRecord]] = {}
    for r in runs:
        cells.setdefault(r.cell, []).append(r)
    out = []
    for cell, members in cells.items():
        done = [r for r in members if r.status == "finished"]
        row = {"cell": cell, "runs": len(members), "finished": len(done),
               "seeds": sorted(r.seed for r in done if r.seed is not None)}
        for name, _, _ in COLUMNS:
            mean, lo, hi = mean_ci95([r.metrics.get(name) for r in done], RANGES.get(name, (None, None)))
            row[name] = {"mean": mean, "ci95": [lo, hi] if lo is not None else None,
                         "n": sum(r.metrics.get(name) is not None for r in done)}
        out.append(row)
    return out


def _fmt(stat: dict, fmt: str) -> str:
    mean, ci = stat["mean"], stat["ci95"]
    if not math.isfinite(mean):
        return "–"
    scale, spec, unit = (100.0, ".1f", " %") if fmt == "pct" else (1.0, fmt, "")
    text = f"{mean * scale:{spec}}{unit}"
    if ci is not None:
        text += f" [{ci[0] * scale:{spec}}, {ci[1] * scale:{spec}}]"
    return text


def markdown(cells: list[dict], runs: list[RunRecord], sweep_dir: str, common: Optional[list] = None) -> str:
    """The report as Markdown: the table of cells, then the runs that did not finish."""
    head = ["cell", "finished / runs", "seeds"] + [name for name, _, _ in COLUMNS]
    lines = [f"# Sweep {sweep_dir}", ""]
    if common:
        lines += ["Common overrides: " + " ".join(f"`{o}`" for o in common), ""]
    lines += ["Mean over finished seeds with a 95 % Student-t interval in brackets.", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for c in cells:
        vals = [c["cell"], f"{c['finished']} / {c['runs']}", ",".join(map(str, c["seeds"])) or "–"]
        vals += [_fmt(c[name], fmt) for name, _, fmt in COLUMNS]
        lines.append("| " + " | ".join(vals) + " |")
    bad = [r for r in runs if r.status != "finished"]
    if bad:
        lines += ["", f"## Runs not finished ({len(bad)} of {len(runs)})", ""]
        for r in bad:
            lines.append(f"- job {r.job} ({r.cell}, seed {r.seed}): **{r.status}**: {r.reason}")
    return "\n".join(lines) + "\n"


def plot_curves(runs: list[RunRecord], out, curve: str) -> Optional[Path]:
    """One learning curve per cell: ``curve`` per training episode, the mean over the
    finished seeds with a shaded 95 % interval. ``None`` without data."""
    from matplotlib.ticker import MaxNLocator

    from peg_torchrl.evaluation.plots import _figure, _save

    cells: dict[str, list[RunRecord]] = {}
    for r in runs:
        if r.status == "finished" and r.curve:
            cells.setdefault(r.cell, []).append(r)
    if not cells:
        return None
    without = sorted({r.cell for r in runs if r.status == "finished" and not r.curve})
    fig = _figure((8, 4.8))
    ax = fig.add_subplot()
    for k, (cell, members) in enumerate(cells.items()):
        steps = sorted({s for r in members for s in r.curve})
        stats = [mean_ci95([r.curve.get(s) for r in members], RANGES.get(curve, (None, None))) for s in steps]
        mean = np.array([s[0] for s in stats])
        ax.plot(steps, mean, "-o", ms=3, color=f"C{k}", label=f"{cell} (n={len(members)})")
        lo = np.array([s[1] if s[1] is not None else np.nan for s in stats])
        hi = np.array([s[2] if s[2] is not None else np.nan for s in stats])
        if np.isfinite(lo).any():
            ax.fill_between(steps, lo, hi, color=f"C{k}", alpha=0.2)
    label = {"insertion_time_ma5_s": "insertion time (s), 5-episode mean",
             "insertion_time_s": "insertion time (s)", "success": "training success rate",
             "generator_reward": "generator reward", "loss_discriminator": "discriminator loss"}
    bc = any("algo=bc" in r.overrides for rs in cells.values() for r in rs)  # its steps are epochs
    ax.set_xlabel("training episode (BC: epoch)" if bc else "training episode")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel(label.get(curve, curve))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    title = "mean over seeds, shaded: 95 % interval"
    if without:  # e.g. BC: it trains epochs on the demos and has no per-episode insertion time
        title += f"\nno {curve} curve: {', '.join(without)}"
    ax.set_title(title, fontsize=9)
    return _save(fig, out)


def report_sweep(sweep_dir, out_dir=None, curve: str = "insertion_time_ma5_s",
                 verbose: bool = True) -> SweepReport:
    """Write ``report.md``, ``report.json`` and ``report.png`` (the learning curves) for a
    multirun dir into ``out_dir`` (default: the sweep dir) and print the table."""
    sweep_dir = Path(sweep_dir)
    runs = collect_runs(sweep_dir, curve)
    common = _label_cells(runs)
    cells = aggregate(runs)
    out_dir = Path(out_dir) if out_dir is not None else sweep_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    text = markdown(cells, runs, str(sweep_dir), common)
    report = SweepReport(str(sweep_dir), runs, cells, curve, common=common)
    plot = plot_curves(runs, out_dir / "report.png", curve)
    report.plot_path = str(plot) if plot else None
    report.table_path = str(out_dir / "report.md")
    report.json_path = str(out_dir / "report.json")
    for path, content in ((out_dir / "report.md", text),
                          (out_dir / "report.json", json.dumps(report.to_dict(), indent=2, default=str))):
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(content)
        os.replace(tmp, path)
    if verbose:
        print(text)
        print(f"saved {report.table_path}, {report.json_path}" + (f", {report.plot_path}" if plot else
                                                                   " (no learning curves to plot)"))
    return report
