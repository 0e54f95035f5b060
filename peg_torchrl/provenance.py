"""Where a figure was measured: the package versions, the code's commit and the machine.

:func:`environment` is what a benchmark result, a checkpoint, an exported policy and a
dataset's ``meta.json`` store, so that a figure read later says what it was measured with;
:func:`differences` says whether a saved result may be reused in the environment at hand
(the keys of :data:`FIGURE_KEYS` equal). Standard library only.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import subprocess
import sys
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


@functools.cache
def _source(root: Path) -> tuple:
    """The commit, dirty flag and code digest of ``root``, read once per process: the code
    that runs is the code imported at the start, whatever the tree holds later."""
    state = git_state(root)
    return state["commit"], state["dirty"], code_digest(root)


#: The keys of :func:`environment` that move a figure: a saved result is reused only when
#: they are equal. The commit and the dirty flag are compared through the code's digest;
#: cores and threads are recorded, not compared (they change the time, not the outcome).
FIGURE_KEYS = ("python", *PACKAGES, "code", "cpu")


def environment(root: Path = ROOT) -> dict:
    """The environment of a measurement: Python and :data:`PACKAGES` versions, the git commit
    and whether the tree had uncommitted changes, the code's digest (:func:`code_digest`),
    the CPU model, the cores available and torch's intra-op threads (``None`` when torch is
    not imported)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    torch = sys.modules.get("torch")
    threads = torch.get_num_threads() if torch is not None and hasattr(torch, "get_num_threads") else None
    commit, dirty, code = _source(Path(root))
    return {"python": platform.python_version(), **{name: _version(name) for name in PACKAGES},
            "commit": commit, "dirty": dirty, "code": code, "cpu": cpu_model(), "cores": cores,
            "threads": threads}


def differences(recorded: Optional[dict], now: dict, keys=FIGURE_KEYS) -> list[str]:
    """``"name recorded -> now"`` for each of ``keys`` that differs between a saved
    result's environment and ``now`` (a result that recorded none: one entry saying so)."""
    if not recorded:
        return ["no environment recorded"]
    return [f"{k} {recorded.get(k, 'not recorded')} -> {now.get(k)}" for k in keys
            if recorded.get(k, "not recorded") != now.get(k)]


def environment_id(env: dict) -> str:
    """A short id (12 hex digits) of an environment's :data:`FIGURE_KEYS` values: equal ids,
    reusable results."""
    import json

    return hashlib.sha256(json.dumps([env.get(k) for k in FIGURE_KEYS]).encode()).hexdigest()[:12]


def describe(env: dict) -> str:
    """One line naming an environment: versions, commit (``+dirty``), code digest, CPU."""
    commit = (env.get("commit") or "unknown")[:12] + ("+dirty" if env.get("dirty") else "")
    versions = ", ".join(f"{k} {env.get(k)}" for k in ("python", *PACKAGES))
    return f"{versions}; commit {commit}, code {env.get('code')}; {env.get('cpu')}"
