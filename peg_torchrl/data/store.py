"""``DemoStore``: one dataset directory of demonstrations, appended to atomically.

Layout of a dataset directory::

    meta.json          versioned metadata (schema, clearance, control rate, units, source,
                       seeds, package version) and the list of episodes
    steps-000003/      the steps of all episodes: a memory-mapped TensorDict [N]
                       (``TensorDict.memmap``) in TorchRL's layout (see ``layout.FIELDS``)

``meta.json`` is the commit point. Appending an episode writes the new steps (old + new)
into a hidden temporary directory, renames it to the next ``steps-*`` name, then replaces
``meta.json`` atomically: a process killed at any point leaves either the old dataset or
the new one, never a mixture. Directories that ``meta.json`` does not name are leftovers of
an interrupted append; reading ignores them and the next append removes them.
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import math
import os
import shutil
import socket
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection

from peg_torchrl import __version__, simulator_versions
from peg_torchrl.data.layout import (
    FIELDS,
    FORMAT_NAME,
    SCHEMA_VERSION,
    SOURCES,
    UNITS,
    dtype_name,
    key_name,
)
from peg_torchrl.provenance import environment

META_FILE = "meta.json"
_STEPS_PREFIX = "steps-"
_TMP_PREFIX = ".tmp-"


class DemoDataError(ValueError):
    """A dataset (or an episode to append) is missing, damaged or does not fit.

    ``file`` is the file or directory at fault, ``field`` the field (``"next.pose"``, a
    ``meta.json`` entry) or ``None``, ``problem`` what is wrong and what was expected.
    """

    def __init__(self, file, field: Optional[str], problem: str):
        self.file, self.field, self.problem = str(file), field, problem
        where = f"{file}: field {field!r}" if field else f"{file}"
        super().__init__(f"{where}: {problem}")


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def field_checksums(steps_dir) -> dict[str, str]:
    """SHA-256 of every field file of a steps directory, by field name (``next.reward``):
    written into ``meta.json`` (``steps_sha256``) by each append, checked by each load."""
    out = {}
    for key in FIELDS:
        digest = hashlib.sha256()
        with open(field_file(steps_dir, key), "rb") as f:
            for block in iter(lambda f=f: f.read(1 << 20), b""):
                digest.update(block)
        out[key_name(key)] = digest.hexdigest()
    return out


def read_fields(steps_dir, n: int, checksums: Optional[dict] = None) -> TensorDict:
    """The ``n`` steps of a steps directory, copied into memory from read-only maps of its
    ``.memmap`` files with the layout's own shapes and dtypes (:data:`FIELDS`): loading
    never writes, and a file's header (tensordict's ``meta.json`` in the directory, which a
    damaged dataset may contradict) is not trusted. ``checksums`` (field name -> SHA-256 of
    the file, as :func:`field_checksums` wrote them): each copy is checked against its own
    (the files are raw arrays, so the copy's bytes are the file's). Sizes are checked by the
    caller."""
    steps = TensorDict(batch_size=[n])
    for key, (shape, dtype) in FIELDS.items():
        file, name = field_file(steps_dir, key), key_name(key)
        np_dtype = torch.empty((), dtype=dtype).numpy().dtype
        try:
            mapped = np.memmap(file, dtype=np_dtype, mode="r", shape=(n, *shape)) if n else \
                np.empty((0, *shape), dtype=np_dtype)
            values = np.array(mapped)  # a copy: the map closes with it
        except (OSError, ValueError) as e:
            raise DemoDataError(file, name, f"cannot be read ({type(e).__name__}: {e}): "
                                "the file is truncated or damaged") from None
        del mapped
        if checksums is not None and hashlib.sha256(values.tobytes()).hexdigest() != checksums.get(name):
            raise DemoDataError(file, name, "its SHA-256 differs from the one meta.json recorded "
                                "(steps_sha256): the file changed after it was written (a flipped bit, "
                                "an edit); record the dataset again, or read it with verify=False "
                                "(demos.verify=false) to use it anyway")
        steps.set(key, torch.from_numpy(values))
    return steps


def field_file(steps_dir: Path, key) -> Path:
    """The ``.memmap`` file that ``TensorDict.memmap`` writes for ``key``."""
    parts = key if isinstance(key, tuple) else (key,)
    return Path(steps_dir).joinpath(*parts[:-1], f"{parts[-1]}.memmap")


# --- validation -----------------------------------------------------------------------
def validate_steps(steps: TensorDictBase, where, episodes: Optional[list] = None,
                   file_of=None) -> None:
    """Check that ``steps`` is a flat ``[N]`` TensorDict of whole episodes in the dataset
    layout: every field of ``layout.FIELDS`` with its shape and dtype, finite numbers,
    one-hot actions, consistent done flags, ``is_init`` at each episode start and
    ``("next", "done")`` at each episode end. ``episodes`` (from ``meta.json``) adds a
    check of the episode index against the listed lengths. Raises :class:`DemoDataError`
    naming ``where`` (or ``file_of(key)`` for a field) and the field."""
    def fail(key, problem):
        raise DemoDataError(file_of(key) if file_of and key else where, key_name(key) if key else None,
                            problem)

    if not is_tensor_collection(steps):
        fail(None, f"got a {type(steps).__name__}, expected a TensorDict of steps")
    if steps.batch_dims != 1:
        fail(None, f"batch size {list(steps.batch_size)}, expected [N] (one flat dimension of steps)")
    n = steps.batch_size[0]
    if n == 0:
        fail(None, "no steps, expected at least one")
    keys = set(steps.keys(include_nested=True, leaves_only=True))
    for key, (shape, dtype) in FIELDS.items():
        if key not in keys:
            fail(key, f"missing, expected {dtype_name(dtype)} of shape {[n, *shape]}")
        value = steps.get(key)
        if tuple(value.shape) != (n, *shape):
            fail(key, f"shape {list(value.shape)}, expected {[n, *shape]}")
        if value.dtype != dtype:
            fail(key, f"dtype {dtype_name(value.dtype)}, expected {dtype_name(dtype)}")
        if dtype.is_floating_point:
            bad = ~torch.isfinite(value.reshape(n, -1)).all(-1)
            if bad.any():
                i = int(bad.nonzero()[0])
                fail(key, f"non-finite value {value[i].tolist()} at step {i} "
                          f"(episode {int(steps['episode'][i])}), expected finite numbers")
    action = steps.get("action")
    bad = ~(((action == 0) | (action == 1)).all(-1) & (action.sum(-1) == 1))
    if bad.any():
        i = int(bad.nonzero()[0])
        fail("action", f"{action[i].tolist()} at step {i} is not a one-hot of the 4 actions")
    for prefix in ((), ("next",)):
        done, term, trunc = (steps.get((*prefix, k)) for k in ("done", "terminated", "truncated"))
        if not torch.equal(done, term | trunc):
            i = int((done != (term | trunc)).reshape(n, -1).any(-1).nonzero()[0])
            fail((*prefix, "done") if prefix else "done",
                 f"differs from terminated | truncated at step {i}")
    if steps.get("done").any():
        i = int(steps.get("done").reshape(n).nonzero()[0])
        fail("done", f"True at step {i}: a stored step must not start from a finished state")
    episode = steps.get("episode")
    jumps = episode[1:] - episode[:-1]
    if ((jumps != 0) & (jumps != 1)).any():
        i = int(((jumps != 0) & (jumps != 1)).nonzero()[0]) + 1
        fail("episode", f"jumps from {int(episode[i - 1])} to {int(episode[i])} at step {i}, "
                        "expected consecutive episode indices")
    starts = torch.ones(n, dtype=torch.bool)
    starts[1:] = jumps != 0
    ends = torch.ones(n, dtype=torch.bool)
    ends[:-1] = jumps != 0
    is_init = steps.get("is_init").reshape(n)
    if not torch.equal(is_init, starts):
        i = int((is_init != starts).nonzero()[0])
        fail("is_init", f"{bool(is_init[i])} at step {i}, expected True exactly at each episode's first step")
    done = steps.get(("next", "done")).reshape(n)
    if not torch.equal(done, ends):
        i = int((done != ends).nonzero()[0])
        fail(("next", "done"), f"{bool(done[i])} at step {i} (episode {int(episode[i])}), "
                               "expected True exactly at each episode's last step")
    if episodes is not None:
        lengths = torch.bincount(episode - episode[0]).tolist()
        listed = [int(e["length"]) for e in episodes]
        if int(episode[0]) != 0 or lengths != listed:
            fail("episode", f"episode lengths {lengths} (first index {int(episode[0])}) do not match "
                            f"meta.json's {listed}: the dataset is damaged")


#: The largest ``meta.json`` read (a dataset of 10⁵ episodes needs about 20 MB).
MAX_META_BYTES = 64 * 2**20
#: The deepest nesting a ``meta.json`` may have (the task config is 3 levels deep).
MAX_META_DEPTH = 8


def _no_constant(name: str):
    raise ValueError(f"{name} is no JSON number")


def _depth(value: Any, limit: int) -> int:
    """Nesting depth of a JSON value, counted up to ``limit + 1`` (no recursion)."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, depth = stack.pop()
        deepest = max(deepest, depth)
        if deepest > limit:
            return deepest
        if isinstance(item, dict):
            stack.extend((v, depth + 1) for v in item.values())
        elif isinstance(item, list):
            stack.extend((v, depth + 1) for v in item)
    return deepest


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


#: Optional per-episode fields and what each must hold.
_EPISODE_FIELDS = {
    "seed": (lambda v: v is None or _is_count(v), "an integer >= 0 or null"),
    "attempt": (lambda v: v is None or _is_count(v), "an integer >= 0 or null"),
    "success": (lambda v: isinstance(v, bool), "true or false"),
    "insertion_time_s": (lambda v: v is None or (_is_number(v) and v >= 0), "a number >= 0 or null"),
    "recorded_utc": (lambda v: isinstance(v, str), "a string"),
    "source": (lambda v: isinstance(v, str), "a string"),
}


def check_meta(meta: Any, file) -> dict:
    """Validate a parsed ``meta.json`` whole, optional fields included (types, finite
    numbers, ranges, nesting depth); returns it. Raises :class:`DemoDataError` before
    anything reads the steps or appends to them."""
    def fail(field, problem):
        raise DemoDataError(file, field, problem)

    if _depth(meta, MAX_META_DEPTH) > MAX_META_DEPTH:
        fail(None, f"nested deeper than {MAX_META_DEPTH} levels: not the meta.json peg-collect writes")

    if not isinstance(meta, dict):
        fail(None, f"holds a {type(meta).__name__}, expected a JSON object")
    if meta.get("format") != FORMAT_NAME:
        fail("format", f"{meta.get('format')!r}, expected {FORMAT_NAME!r}: not a peg-torchrl dataset")
    version = meta.get("schema_version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        fail("schema_version", f"{version!r}, expected an integer >= 1")
    if version > SCHEMA_VERSION:
        fail("schema_version", f"{version} was written by a newer peg-torchrl "
                               f"({meta.get('package_version')}); this version reads up to "
                               f"{SCHEMA_VERSION}: upgrade peg-torchrl")
    for name in ("clearance_um", "control_timestep_s"):
        value = meta.get(name)
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
            fail(name, f"{value!r}, expected a number > 0")
    if meta.get("source") not in SOURCES:
        fail("source", f"{meta.get('source')!r}, expected one of {SOURCES}")
    for name in ("generation", "n_steps"):
        value = meta.get(name)
        if not _is_count(value):
            fail(name, f"{value!r}, expected an integer >= 0")
    episodes = meta.get("episodes")
    if not isinstance(episodes, list):
        fail("episodes", f"{type(episodes).__name__}, expected a list")
    start = 0
    for i, ep in enumerate(episodes):
        if not isinstance(ep, dict) or ep.get("index") != i or ep.get("start") != start:
            fail(f"episodes[{i}]", f"{ep!r}, expected index {i} starting at step {start}")
        length = ep.get("length")
        if not isinstance(length, int) or isinstance(length, bool) or length < 1:
            fail(f"episodes[{i}].length", f"{length!r}, expected an integer >= 1")
        for name, (ok, expected) in _EPISODE_FIELDS.items():
            if name in ep and not ok(ep[name]):
                fail(f"episodes[{i}].{name}", f"{ep[name]!r}, expected {expected}")
        start += length
    if start != meta["n_steps"]:
        fail("n_steps", f"{meta['n_steps']}, but the episodes add up to {start} steps")
    steps_dir = meta.get("steps_dir")
    if episodes and not (isinstance(steps_dir, str) and steps_dir.startswith(_STEPS_PREFIX)
                         and "/" not in steps_dir and "\\" not in steps_dir):
        fail("steps_dir", f"{steps_dir!r}, expected the name of a {_STEPS_PREFIX}* directory")
    for name in ("task", "recorder", "units", "fields", "simulator_versions", "environment"):
        if meta.get(name) is not None and not isinstance(meta[name], dict):
            fail(name, f"a {type(meta[name]).__name__}, expected a JSON object")
    task = meta.get("task")
    if task is not None:
        for group, values in task.items():
            if not isinstance(values, dict):
                fail(f"task.{group}", f"a {type(values).__name__}, expected a JSON object of settings")
    recorder = meta.get("recorder")
    if recorder is not None:
        if recorder.get("settings") is not None and not isinstance(recorder["settings"], dict):
            fail("recorder.settings", f"a {type(recorder['settings']).__name__}, expected a JSON object")
        if "label" in recorder and not isinstance(recorder["label"], str):
            fail("recorder.label", f"{recorder['label']!r}, expected a string")
    seed = meta.get("seed")
    if seed is not None and not (isinstance(seed, int) and not isinstance(seed, bool)):
        fail("seed", f"{seed!r}, expected an integer or null")
    sums = meta.get("steps_sha256")
    if sums is not None:
        names = sorted(key_name(k) for k in FIELDS)
        if not (isinstance(sums, dict) and sorted(sums) == names
                and all(isinstance(v, str) and len(v) == 64 for v in sums.values())):
            fail("steps_sha256", f"expected a SHA-256 (64 hex digits) for each of the fields {names}")
    return meta


# --- the store --------------------------------------------------------------------------
class DemoStore:
    """A dataset directory of demonstration episodes (see the module docstring).

    Example:
        >>> store = DemoStore.create("demos/mine", clearance_um=6.0, source="scripted")
        >>> store.append(steps, seed=0)      # steps: a [T] TensorDict of one episode
        0
        >>> store.read()["pose"].shape       # all steps, validated, in memory
        torch.Size([T, 6])
    """

    def __init__(self, path):
        self.path = Path(path)

    @property
    def meta_file(self) -> Path:
        return self.path / META_FILE

    def exists(self) -> bool:
        """Whether ``path`` holds a dataset (a ``meta.json``), valid or not."""
        return self.meta_file.is_file()

    # --- creating ------------------------------------------------------------------
    @classmethod
    def create(cls, path, *, clearance_um: float, source: str, control_timestep_s: float = 0.01,
               task: Optional[Mapping] = None, recorder: Optional[Mapping] = None,
               seed: Optional[int] = None, exist_ok: bool = True) -> DemoStore:
        """Create an empty dataset at ``path``, or open the one there (``exist_ok``) after
        checking that it was recorded with the same clearance, control rate and source."""
        if source not in SOURCES:
            raise ValueError(f"source={source!r} is invalid: expected one of {SOURCES}")
        if not clearance_um > 0 or not control_timestep_s > 0:
            raise ValueError(f"clearance_um={clearance_um!r}, control_timestep_s={control_timestep_s!r} "
                             "are invalid: expected numbers > 0")
        store = cls(path)
        if store.exists():
            if not exist_ok:
                raise FileExistsError(f"{store.path}: a dataset exists already")
            meta = store.read_meta()
            for name, want in (("clearance_um", clearance_um), ("control_timestep_s", control_timestep_s),
                               ("source", source)):
                if meta[name] != want and not (isinstance(want, float) and math.isclose(meta[name], want)):
                    raise DemoDataError(store.meta_file, name, f"the dataset has {meta[name]!r}, the "
                                        f"recording uses {want!r}: record into another directory")
            return store
        if store.path.exists() and (not store.path.is_dir() or any(store.path.iterdir())):
            raise DemoDataError(store.path, None, "exists and is not a dataset (no meta.json): refusing "
                                "to write into it; expected a new or an empty directory")
        store.path.mkdir(parents=True, exist_ok=True)
        meta = {
            "format": FORMAT_NAME,
            "schema_version": SCHEMA_VERSION,
            "package_version": __version__,
            # the MuJoCo release of a simulated recording ("hardware" recordings: none)
            "simulator_versions": simulator_versions() if source != "hardware" else None,
            # the versions, commit and machine the dataset was started with
            "environment": environment(),
            "created_utc": _now(),
            "updated_utc": _now(),
            "source": source,
            "clearance_um": float(clearance_um),
            "control_timestep_s": float(control_timestep_s),
            "control_rate_hz": 1.0 / float(control_timestep_s),
            "seed": seed,
            "units": UNITS,
            "fields": {key_name(k): {"shape": list(s), "dtype": dtype_name(d)}
                       for k, (s, d) in FIELDS.items()},
            "task": dict(task) if task is not None else None,
            "recorder": dict(recorder) if recorder is not None else None,
            "generation": 0,
            "steps_dir": None,
            "n_steps": 0,
            "episodes": [],
        }
        with store._lock():
            store._write_meta(meta)
        return store

    # --- reading -------------------------------------------------------------------
    def read_meta(self) -> dict:
        """``meta.json``, validated. Raises :class:`DemoDataError` when the directory is
        missing, empty, not a dataset, or the file is damaged or from a newer schema."""
        if not self.path.exists():
            raise DemoDataError(self.path, None, "no such dataset directory")
        if not self.path.is_dir():
            raise DemoDataError(self.path, None, "is not a directory, expected a dataset directory")
        if not self.meta_file.is_file():
            if not any(self.path.iterdir()):
                raise DemoDataError(self.path, None, "empty directory, expected a dataset "
                                    f"({META_FILE} and {_STEPS_PREFIX}*/) as peg-collect writes")
            raise DemoDataError(self.meta_file, None, "missing: not a peg-torchrl dataset directory")
        size = self.meta_file.stat().st_size
        if size > MAX_META_BYTES:
            raise DemoDataError(self.meta_file, None, f"{size} bytes, expected at most {MAX_META_BYTES}: "
                                "not the meta.json peg-collect writes")
        try:
            meta = json.loads(self.meta_file.read_text(encoding="utf-8"), parse_constant=_no_constant)
        except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as e:
            raise DemoDataError(self.meta_file, None,
                                f"is not valid JSON ({e}): truncated or damaged") from None
        except RecursionError:
            raise DemoDataError(self.meta_file, None, "is nested too deeply to be the meta.json peg-collect "
                                "writes") from None
        return check_meta(meta, self.meta_file)

    def __len__(self) -> int:
        return len(self.read_meta()["episodes"])

    def episodes(self) -> list[dict]:
        """Per-episode records of ``meta.json`` (start, length, seed, success, ...)."""
        return self.read_meta()["episodes"]

    def read(self, meta: Optional[dict] = None, verify: bool = True) -> TensorDict:
        """All steps ``[N]``, validated against ``meta.json``, copied into memory (the files
        are only read). Raises :class:`DemoDataError` naming the file and field at fault.

        ``verify``: check every field file against the SHA-256 the last append recorded
        (``steps_sha256``; a dataset written before checksums has none to check), so that a
        corruption that leaves finite values (a flipped mantissa bit, a zeroed field) is
        found; ``False`` skips it (callers record that they did)."""
        meta = self.read_meta() if meta is None else meta
        if not meta["episodes"]:
            raise DemoDataError(self.meta_file, "episodes", "empty: the dataset holds no episode yet")
        steps_dir = self.path / meta["steps_dir"]
        if not steps_dir.is_dir():
            raise DemoDataError(steps_dir, None, "missing, but meta.json names it: the dataset is damaged")
        n = meta["n_steps"]
        for key, (shape, dtype) in FIELDS.items():
            file = field_file(steps_dir, key)
            expected = n * math.prod(shape) * torch.empty((), dtype=dtype).element_size()
            if not file.is_file():
                raise DemoDataError(file, key_name(key), "missing: the dataset is truncated or damaged")
            size = file.stat().st_size
            if size != expected:
                raise DemoDataError(file, key_name(key), f"{size} bytes, expected {expected} ({n} steps of "
                                    f"{dtype_name(dtype)} {list(shape)}): the file is truncated or damaged")
        steps = read_fields(steps_dir, n, meta.get("steps_sha256") if verify else None)
        validate_steps(steps, steps_dir, meta["episodes"], file_of=lambda key: field_file(steps_dir, key))
        return steps

    # --- appending -----------------------------------------------------------------
    def append(self, steps: TensorDictBase, *, seed: Optional[int] = None,
               info: Optional[Mapping] = None) -> int:
        """Append one episode (a ``[T]`` TensorDict in the dataset layout; its ``episode``
        field is set here) atomically; returns its index. ``seed`` and ``info`` (JSON
        values) are recorded in ``meta.json``. Nothing on disk changes if it fails."""
        where = f"{self.path}: episode to append"
        if not is_tensor_collection(steps) or steps.batch_dims != 1:
            raise DemoDataError(where, None, "expected a TensorDict of shape [T] (one episode)")
        missing = [key_name(k) for k in FIELDS if k not in steps.keys(include_nested=True, leaves_only=True)]
        if missing:
            raise DemoDataError(where, missing[0], f"missing (all missing: {missing})")
        episode = steps.select(*FIELDS).to_tensordict()
        with self._lock():
            meta = self.read_meta()
            index = len(meta["episodes"])
            episode.set("episode", torch.full((episode.batch_size[0],), index, dtype=torch.int64))
            validate_steps(episode, where)
            old = self.read(meta) if meta["episodes"] else None
            self._remove_leftovers(meta)
            full = episode if old is None else torch.cat([old, episode])
            generation = meta["generation"] + 1
            name = f"{_STEPS_PREFIX}{generation:06d}"
            tmp = self.path / f"{_TMP_PREFIX}{name}-{uuid.uuid4().hex[:8]}"
            full.memmap(prefix=tmp)
            _fsync_tree(tmp)
            checksums = field_checksums(tmp)
            os.rename(tmp, self.path / name)
            length = episode.batch_size[0]
            success = bool(episode.get(("next", "terminated"))[-1])
            record = {
                "index": index,
                "start": meta["n_steps"],
                "length": length,
                "seed": seed,
                "success": success,
                "insertion_time_s": round(length * meta["control_timestep_s"], 6) if success else None,
                "recorded_utc": _now(),
                **dict(info or {}),
            }
            old_dir = meta["steps_dir"]
            new_meta = dict(meta, generation=generation, steps_dir=name, n_steps=meta["n_steps"] + length,
                            episodes=[*meta["episodes"], record], steps_sha256=checksums, updated_utc=_now())
            self._write_meta(new_meta)
            if old_dir is not None:
                _remove_tree(self.path / old_dir)
        return index

    # --- helpers -------------------------------------------------------------------
    @contextlib.contextmanager
    def _lock(self):
        """An exclusive advisory lock on the dataset (released by the OS if killed)."""
        self.path.mkdir(parents=True, exist_ok=True)
        try:
            import fcntl
        except ImportError:  # not POSIX: no inter-process lock
            yield
            return
        with open(self.path / ".lock", "a") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)

    def _write_meta(self, meta: dict) -> None:
        tmp = self.path / f"{_TMP_PREFIX}{META_FILE}-{uuid.uuid4().hex[:8]}"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(meta, f, indent=2, allow_nan=False, ensure_ascii=False)
            f.flush()
            os.fsync(f.fileno())
        _commit_file(tmp, self.meta_file)
        _fsync_dir(self.path)

    def _remove_leftovers(self, meta: dict) -> None:
        """Remove what an interrupted append left: temporary entries and ``steps-*``
        directories that ``meta.json`` does not name."""
        for entry in self.path.iterdir():
            if entry.name.startswith(_TMP_PREFIX) or (
                    entry.name.startswith(_STEPS_PREFIX) and entry.name != meta["steps_dir"]):
                _remove_tree(entry)


#: Datasets this process holds the writer lock of (path -> depth): the lock is reentrant
#: within a process, so that a caller holding it can record through another function.
_WRITING: dict[Path, int] = {}


def writer_lock_file(path) -> Path:
    """The writer lock of the dataset at ``path``: ``.<name>.recording.lock`` beside it."""
    path = Path(path)
    return path.parent / f".{path.name}.recording.lock"


@contextlib.contextmanager
def recording(path, what: str, wait: bool = False):
    """Hold the writer lock of the dataset at ``path`` for a whole recording: from choosing
    the next attempt (and so its seed) to the last append, one recorder at a time.

    An exclusive advisory ``flock`` on :func:`writer_lock_file` (released by the OS if the
    holder dies), which names its holder (``what``, pid, host, since when) while held.
    ``wait``: block until the holder is done (the jobs of a sweep recording the same demos
    take turns); else a dataset another process records into raises
    :class:`DemoDataError` naming the dataset and that holder, and nothing is written.
    Reentrant within a process; no lock where ``fcntl`` is missing (not POSIX)."""
    path = Path(path).absolute()
    if _WRITING.get(path):
        _WRITING[path] += 1
        try:
            yield
        finally:
            _WRITING[path] -= 1
        return
    try:
        import fcntl
    except ImportError:
        yield
        return
    lock = writer_lock_file(path)
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            holder = lock.read_text(encoding="utf-8", errors="replace").strip() or "another process"
            raise DemoDataError(path, None, f"another recorder is writing into this dataset ({holder}; "
                                f"lock {lock.name}): wait for it to finish, or record into another "
                                "directory") from None
        try:
            f.truncate(0)
            f.write(f"{what}, pid {os.getpid()} on {socket.gethostname()} since {_now()}")
            f.flush()
            _WRITING[path] = 1
            yield
        finally:
            _WRITING.pop(path, None)
            f.truncate(0)
            f.flush()
            fcntl.flock(f, fcntl.LOCK_UN)


def _commit_file(tmp: Path, target: Path) -> None:
    """The commit point of an append: an atomic rename over ``target``."""
    os.replace(tmp, target)


def _remove_tree(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists():
        path.unlink()


def _fsync_dir(path: Path) -> None:
    if os.name != "posix":
        return
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(path: Path) -> None:
    """Flush every file and directory below ``path`` to disk."""
    for root, _, files in os.walk(path):
        for name in files:
            with open(os.path.join(root, name), "rb+") as f:
                os.fsync(f.fileno())
        _fsync_dir(Path(root))
