"""Checkpoints: one file per iteration, written atomically (temp file, fsync, rename) and
rotated; each carries the run's config, the package version and the simulator's (MuJoCo,
dm_control) versions, and holds tensors and plain data only. Loading refuses a checkpoint of
another version, and one that holds anything else, with a message naming it; a resumed
run's config is compared by the trainer."""

from __future__ import annotations

import os
import pickle
import re
from pathlib import Path
from typing import Optional

import torch

import peg_torchrl

FORMAT = "peg-torchrl-checkpoint"
FORMAT_VERSION = 2  # 2: tensors and plain data only (loads with weights_only=True)
_NAME = re.compile(r"^ckpt_(\d{6})\.pt$")

#: Config entries that do not change the training result (a resumed run may change them).
VOLATILE_KEYS = ("resume", "progress", "plots")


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
               "simulator_versions": peg_torchrl.simulator_versions(), "config": config,
               "iteration": iteration, "state": state}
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


def load_resumable(path) -> dict:
    """:func:`load_checkpoint` of ``path``; for a run dir, the newest checkpoint that reads,
    with a warning naming each damaged one passed over (a file named explicitly gets no
    fallback). Raises :class:`CheckpointError` when none reads."""
    import warnings

    files = checkpoint_files(path)
    damaged = []
    for file in files:
        try:
            payload = load_checkpoint(file)
        except DamagedCheckpointError as exc:
            if Path(path).is_file():
                raise
            damaged.append(str(exc))
            continue
        for problem in damaged:
            warnings.warn(f"{problem}; resuming from the older {file.name}", stacklevel=2)
        return payload
    raise CheckpointError(f"resume={str(path)!r}: no checkpoint reads: {'; '.join(damaged)}")


def load_checkpoint(path) -> dict:
    """Load a checkpoint (tensors and plain data only) and check its format, package version
    and simulator versions (a MuJoCo release changes the trajectories, so the resumed run
    would not be the same run; checkpoints written before these were recorded are not
    checked). Whether a command line agrees with the run's config is the trainer's question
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
    recorded, installed = payload.get("simulator_versions"), peg_torchrl.simulator_versions()
    if recorded is not None and recorded != installed:
        names = sorted(set(recorded) | set(installed))
        diff = ", ".join(f"{k} {recorded.get(k)} vs {installed.get(k)}" for k in names
                         if recorded.get(k) != installed.get(k))
        raise CheckpointError(f"{path}: was written with other simulator versions than installed ({diff}; "
                              "checkpoint vs installed): resume with the versions that wrote it")
    payload["path"] = str(path)
    return payload
