"""Where a figure was measured: the package versions, the code's commit and the machine.

:func:`environment` is what a benchmark result stores beside its figures, so that a figure
read later says what it was measured with (and a reused result can be checked against the
environment at hand). Standard library only.
"""

from __future__ import annotations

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
    and whether the tree had uncommitted changes, the CPU model and the cores available."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"python": platform.python_version(), **{name: _version(name) for name in PACKAGES},
            **git_state(), "cpu": cpu_model(), "cores": cores}
