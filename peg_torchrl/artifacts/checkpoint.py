"""Checkpoints: one file per iteration, written atomically (temp file, fsync, rename) and
rotated; each carries the run's config, the package version, the simulator's (MuJoCo,
dm_control) versions and the environment it was written in
(:func:`peg_torchrl.provenance.environment`), and holds tensors and plain data only. Loading
refuses a checkpoint of another format or package version, and one that holds anything
else, with a message naming it; one written with other simulator, torch, numpy, torchrl,
tensordict or Python versions is refused too unless ``force`` (``resume_force=true``), which
resumes with a warning naming what changed. A resumed run's config is compared by the
trainer."""

from __future__ import annotations

import os
import pickle
import re
import warnings
from pathlib import Path
from typing import Optional

import torch

import peg_torchrl
from peg_torchrl.provenance import changed_code, environment

FORMAT = "peg-torchrl-checkpoint"
FORMAT_VERSION = 2  # 2: tensors and plain data only (loads with weights_only=True)
_NAME = re.compile(r"^ckpt_(\d{6})\.pt$")

#: Config entries that do not change the training result (a resumed run may change them).
VOLATILE_KEYS = ("resume", "resume_force", "progress", "plots")
#: The versions a resumed run must share with its checkpoint (besides the simulator's):
#: another release of any of them changes the numbers from the same seed.
RESUME_PACKAGES = ("python", "torch", "numpy", "torchrl", "tensordict")


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be resumed from (missing, corrupt, other config/version)."""


def nested_differences(a: dict, b: dict, prefix: str = "", *, arrow: str = " -> ",
                       only_in: Optional[tuple[str, str]] = None, skip: tuple = (),
                       rel_tol: float = 0.0) -> list[str]:
    """``"dotted.key: a{arrow}b"`` for every value that differs between two nested dicts,
    keys sorted at each level; dicts on both sides are compared key by key.

    ``only_in``: names of ``a`` and ``b``: a key on one side only is reported as
    ``"dotted.key (only in <name>)"`` (``None``: a missing key compares as ``None``).
    ``skip``: top-level keys left out. ``rel_tol``: numbers within this relative
    tolerance compare equal (0: exact)."""
    out = []
    for key in sorted(set(a) | set(b), key=str):
        if key in skip:
            continue
        name = f"{prefix}{key}"
        if only_in is not None and (key not in a or key not in b):
            out.append(f"{name} (only in {only_in[0] if key in a else only_in[1]})")
            continue
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict):
            out += nested_differences(x, y, name + ".", arrow=arrow, only_in=only_in, rel_tol=rel_tol)
        elif x != y and not (rel_tol and isinstance(x, (int, float)) and isinstance(y, (int, float))
                             and abs(x - y) <= rel_tol * max(abs(x), abs(y))):
            out.append(f"{name}: {x!r}{arrow}{y!r}")
    return out


def checkpoint_dir(run_dir) -> Path:
    return Path(run_dir) / "checkpoints"


def list_checkpoints(directory) -> list[Path]:
    """Checkpoint files of a directory, oldest first."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    return sorted(p for p in directory.iterdir() if _NAME.match(p.name))


def save_checkpoint(directory, iteration: int, state: dict, config: dict, keep: int = 3) -> Path:
    """Write ``state`` as checkpoint ``iteration`` (completed iterations) into ``directory``
    atomically, then delete all but the ``keep`` newest. A crash at any point leaves the
    previous checkpoints intact (at worst a ``.tmp`` file, ignored and overwritten later)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"ckpt_{iteration:06d}.pt"
    tmp = path.with_suffix(".pt.tmp")
    payload = {"format": FORMAT, "format_version": FORMAT_VERSION, "package_version": peg_torchrl.__version__,
               "simulator_versions": peg_torchrl.simulator_versions(), "environment": environment(),
               "config": config, "iteration": iteration, "state": state}
    with open(tmp, "wb") as f:
        torch.save(payload, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    for old in list_checkpoints(directory)[:-keep]:
        old.unlink(missing_ok=True)
    return path


class DamagedCheckpointError(CheckpointError):
    """A checkpoint file that cannot be read (truncated, foreign, or holding more than
    tensors and plain data)."""


def checkpoint_files(path) -> list[Path]:
    """A checkpoint file itself, or a run dir's checkpoints (its ``checkpoints/``), newest
    first. A run dir without any says that there is nothing to resume."""
    path = Path(path)
    if path.is_file():
        return [path]
    for directory in (checkpoint_dir(path), path):
        found = list_checkpoints(directory)
        if found:
            return found[::-1]
    if path.is_dir() and ((path / "config.yaml").is_file() or (path / ".hydra").is_dir()):
        raise CheckpointError(f"resume={str(path)!r}: the run holds no checkpoint yet (it stopped before "
                              "its first iteration ended): nothing to resume; start it again without resume=")
    raise CheckpointError(f"resume={str(path)!r} is invalid: expected a checkpoint file or a run dir "
                          "holding checkpoints/ckpt_*.pt")


def find_checkpoint(path) -> Path:
    """A checkpoint file, or the newest one of a run dir or of its ``checkpoints/``."""
    return checkpoint_files(path)[0]


def load_resumable(path, force: bool = False) -> dict:
    """:func:`load_checkpoint` of ``path``; for a run dir, the newest checkpoint that reads,
    with a warning naming each damaged one passed over (a file named explicitly gets no
    fallback). Raises :class:`CheckpointError` when none reads."""
    files = checkpoint_files(path)
    damaged = []
    for file in files:
        try:
            payload = load_checkpoint(file, force=force)
        except DamagedCheckpointError as exc:
            if Path(path).is_file():
                raise
            damaged.append(str(exc))
            continue
        for problem in damaged:
            warnings.warn(f"{problem}; resuming from the older {file.name}", stacklevel=2)
        return payload
    raise CheckpointError(f"resume={str(path)!r}: no checkpoint reads: {'; '.join(damaged)}")


def load_checkpoint(path, force: bool = False) -> dict:
    """Load a checkpoint (tensors and plain data only) and check its format and package
    version, and the versions it was written with: the simulator's (a MuJoCo release changes
    the trajectories) and :data:`RESUME_PACKAGES` (another torch or numpy changes the numbers
    from the same seed), so the resumed run would not be the run it continues; ``force``
    resumes anyway with a warning naming each change. A checkpoint written before a version
    was recorded is not checked for it; another code digest only warns. Whether a command
    line agrees with the run's config is the trainer's question
    (``peg_torchrl.trainers.run``). Raises :class:`CheckpointError`."""
    path = find_checkpoint(path)
    try:  # tensors and plain data only: unpickling a crafted file never runs its code
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        what = str(exc).split("WeightsUnpickler error:")[-1].strip().splitlines()[0]
        raise DamagedCheckpointError(f"{path}: holds more than tensors and plain data ({what}); a "
                                     "peg-torchrl checkpoint holds nothing else: not loaded") from None
    except Exception as exc:  # a truncated or foreign file
        raise DamagedCheckpointError(f"{path}: cannot be read as a checkpoint ({type(exc).__name__}: "
                                     f"{exc})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise DamagedCheckpointError(f"{path}: is not a peg-torchrl checkpoint")
    if payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format {payload.get('format_version')}, this version "
                              f"reads {FORMAT_VERSION}: resume with the version that wrote it")
    if payload["package_version"] != peg_torchrl.__version__:
        raise CheckpointError(f"{path}: was written by peg-torchrl {payload['package_version']}, this is "
                              f"{peg_torchrl.__version__}: resume with the version that wrote it")
    changed = version_changes(payload)
    if changed:
        what = ", ".join(changed)
        if not force:
            raise CheckpointError(f"{path}: was written with other versions than installed ({what}; "
                                  "checkpoint -> installed), with which the same seed gives other numbers: "
                                  "resume with the versions that wrote it, or pass resume_force=true to "
                                  "resume anyway (its figures then mix two environments)")
        warnings.warn(f"{path}: resuming across a version change ({what}; checkpoint -> installed), "
                      "as resume_force=true asks: the run's figures mix two environments", stacklevel=2)
    recorded = payload.get("environment")
    changed = changed_code(recorded) if recorded else None
    if changed:
        warnings.warn(f"{path}: was written by other code (commit {str(recorded.get('commit'))[:12]}: "
                      f"{changed}): the resumed run continues with this code", stacklevel=2)
    payload["path"] = str(path)
    return payload


def version_changes(payload: dict) -> list[str]:
    """``"name recorded -> installed"`` for each simulator package and each of
    :data:`RESUME_PACKAGES` whose version differs from the one ``payload`` recorded (a
    version not recorded is not compared)."""
    out = []
    recorded, installed = payload.get("simulator_versions") or {}, peg_torchrl.simulator_versions()
    for name in sorted(set(recorded) | set(installed)):
        if name in recorded and recorded.get(name) != installed.get(name):
            out.append(f"{name} {recorded.get(name)} -> {installed.get(name)}")
    env, now = payload.get("environment") or {}, environment()
    out += [f"{name} {env[name]} -> {now.get(name)}" for name in RESUME_PACKAGES
            if name in env and env[name] != now.get(name)]
    return out
