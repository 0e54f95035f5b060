"""Where a figure was measured: the package versions, the code's commit and the machine.

:func:`environment` is what a benchmark result stores beside its figures, so that a figure
read later says what it was measured with (and a reused result can be checked against the
environment at hand). Standard library only.
"""

from __future__ import annotations

import hashlib
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Optional

#: The packages whose versions move the figures.
PACKAGES = ("torch", "numpy", "torchrl", "tensordict", "mujoco", "dm-control")
ROOT = Path(__file__).resolve().parents[1]


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "missing"


def git_state(root: Path = ROOT) -> dict:
    """``{"commit": <sha or None>, "dirty": <bool or None>}`` of the source tree at ``root``
    (``None`` outside a git checkout)."""
    def git(*args: str) -> Optional[str]:
        try:
            out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": None if status is None else bool(status)}


#: The code a simulated figure depends on: the task, the networks and losses, the data, the
#: trainers and the evaluation (``peg_torchrl/<part>``), and the configs. Not the command
#: lines, the robot link or the emulators: they do not move a figure measured in simulation.
FIGURE_CODE = ("envs", "modules", "objectives", "data", "collection", "artifacts", "evaluation", "trainers",
               "bounds.py", "schema.py", "cores.py", "__init__.py")


def code_digest(root: Path = ROOT) -> str:
    """SHA-256 (16 hex digits) of :data:`FIGURE_CODE` and the configs (``conf/**/*.yaml``),
    by path and content; unlike the commit, it does not change when only docs, tests, the
    command lines or the robot side do."""
    digest = hashlib.sha256()
    package = root / "peg_torchrl"
    files = [p for part in FIGURE_CODE for p in
             ((package / part).rglob("*.py") if (package / part).is_dir() else [package / part])]
    files = sorted([*files, *(root / "conf").rglob("*.yaml")])
    for path in files:
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def environment() -> dict:
    """The environment of a measurement: Python and :data:`PACKAGES` versions, the git commit
    and whether the tree had uncommitted changes, the code's digest (:func:`code_digest`),
    the CPU model and the cores available."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"python": platform.python_version(), **{name: _version(name) for name in PACKAGES},
            **git_state(), "code": code_digest(), "cpu": cpu_model(), "cores": cores}
