"""Loading demonstrations: validate a dataset, window it with the env's own transforms,
and hand it over as a TorchRL replay buffer (for the discriminator and BC)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Optional

from tensordict import TensorDict
from torchrl.data import TensorDictReplayBuffer, TensorStorage
from torchrl.data.replay_buffers import ImmutableDatasetWriter, RandomSampler, Sampler
from torchrl.envs.transforms import CatFrames, CatTensors, Compose, Transform

from peg_torchrl.data.store import DemoDataError, DemoStore
from peg_torchrl.envs.transforms import DEFAULT_EPS, DEFAULT_HISTORY, DEFAULT_WINDOW, WindowNorm


@dataclass
class Demos:
    """A dataset read into memory: ``meta`` (``meta.json``) and ``steps`` ``[N]`` (raw)."""

    path: str
    meta: dict
    steps: TensorDict

    @property
    def n_episodes(self) -> int:
        return len(self.meta["episodes"])

    def episode(self, index: int) -> TensorDict:
        """The raw steps ``[T]`` of one episode (negative indices count from the end)."""
        episodes = self.meta["episodes"]
        if not -len(episodes) <= index < len(episodes):
            raise IndexError(f"episode={index} is invalid: {self.path} holds {len(episodes)} episodes")
        ep = episodes[index]
        return self.steps[ep["start"]:ep["start"] + ep["length"]]


def _env_config(env):
    base = env.base_env if hasattr(env, "base_env") else env
    config = getattr(base, "config", None)
    if config is None:
        raise TypeError(f"env={type(env).__name__} is invalid: expected the task's TorchRL env "
                        "(peg_torchrl.envs.make_env)")
    return config


def read_demos(path, *, env=None, clearance_um: Optional[float] = None,
               control_timestep_s: Optional[float] = None, verify: bool = True) -> Demos:
    """Read and validate a dataset (raw steps, in memory).

    ``env`` (the task's TorchRL env) or ``clearance_um``/``control_timestep_s`` give what
    the dataset must match; ``verify=False`` skips the files' checksums
    (:meth:`DemoStore.read`). Raises :class:`DemoDataError` naming the file, the field and
    the problem.
    """
    store = DemoStore(path)
    meta = store.read_meta()
    if env is not None:
        config = _env_config(env)
        clearance_um = config.geometry.clearance_um if clearance_um is None else clearance_um
        if control_timestep_s is None:
            control_timestep_s = config.episode.control_timestep_s
    wanted = (("clearance_um", clearance_um, "µm"), ("control_timestep_s", control_timestep_s, "s"))
    for name, want, unit in wanted:
        if want is not None and not math.isclose(meta[name], want, rel_tol=1e-9):
            raise DemoDataError(store.meta_file, name, f"the dataset was recorded with {meta[name]:g} "
                                f"{unit}, the env in use has {want:g} {unit}: record demonstrations for "
                                "this env")
    return Demos(str(store.path), meta, store.read(meta, verify=verify))


def transform_settings(env) -> dict:
    """``window``, ``eps``, ``history`` and ``obs_keys`` of the windowing transforms of a
    TorchRL env built by :func:`peg_torchrl.envs.make_env` (``history`` 0 when absent)."""
    found: dict = {"history": 0}
    raw_key = None

    def walk(t: Transform):
        nonlocal raw_key
        if isinstance(t, Compose):
            for child in t.transforms:
                walk(child)
        elif isinstance(t, WindowNorm):
            found["eps"] = t.eps
        elif isinstance(t, CatTensors) and list(t.out_keys) == ["observation_raw"]:
            found["obs_keys"] = tuple(t.in_keys)
            raw_key = t.out_keys[0]
        elif isinstance(t, CatFrames):
            if t.out_keys[0] == "action_history":
                found["history"] = t.N
            elif t.out_keys[0] == raw_key or t.out_keys[0] == "observation_raw":
                found["window"] = t.N

    transform = getattr(env, "transform", None)
    if transform is not None:
        walk(transform)
    missing = {"window", "eps", "obs_keys"} - set(found)
    if missing:
        raise ValueError(f"env has no windowed LayerNorm transform (missing {sorted(missing)}): "
                         "pass window, eps, history and obs_keys to load_demos")
    return found


def window_demos(steps: TensorDict, window: int = DEFAULT_WINDOW, eps: float = DEFAULT_EPS,
                 history: int = DEFAULT_HISTORY, obs_keys: Sequence[str] = ("pose", "wrench")) -> TensorDict:
    """Apply the env's offline transforms (``make_transforms(..., offline=True)``) to raw
    steps ``[N]``: adds ``observation`` [window, D], ``observation_raw`` and
    ``action_history`` [history, 4] at the root and under ``"next"``."""
    from peg_torchrl.envs import make_transforms

    transforms = make_transforms(window, eps, history, obs_keys, discrete=history > 0, offline=True)
    out = transforms(steps.clone(False).refine_names("time"))  # CatFrames unfolds along "time"
    out.names = [None]
    return out


def load_demos(path, *, env=None, clearance_um: Optional[float] = None, window: Optional[int] = None,
               eps: Optional[float] = None, history: Optional[int] = None,
               obs_keys: Optional[Sequence[str]] = None, batch_size: Optional[int] = None,
               sampler: Optional[Sampler] = None, transform: bool = True,
               device: str = "cpu", verify: bool = True) -> TensorDictReplayBuffer:
    """Load a dataset as a replay buffer of transitions ready for the discriminator and BC.

    The dataset is validated (keys, shapes, dtypes, finiteness, schema version, clearance
    and control rate against ``env`` or ``clearance_um``); then, unless ``transform`` is
    false, windowed with the transforms of ``env`` (its ``window``, ``eps``, ``history``,
    ``obs_keys``; explicit arguments win; defaults without an env). The buffer is
    read-only (``ImmutableDatasetWriter``) and samples ``batch_size`` transitions with
    ``sampler`` (uniform by default); ``verify=False`` skips the files' checksums. Raises
    :class:`DemoDataError` on a bad dataset.

    Example:
        >>> env = make_env(seed=0, clearance_um=6.0)
        >>> rb = load_demos("data/demos/scripted", env=env, batch_size=256)
        >>> batch = rb.sample()   # observation [256, 16, 12], action [256, 4], ...
    """
    demos = read_demos(path, env=env, clearance_um=clearance_um, verify=verify)
    steps = demos.steps
    if transform:
        settings = transform_settings(env) if env is not None else {}
        given = dict(window=window, eps=eps, history=history, obs_keys=obs_keys)
        defaults = dict(window=DEFAULT_WINDOW, eps=DEFAULT_EPS, history=DEFAULT_HISTORY,
                        obs_keys=("pose", "wrench"))
        kwargs = {k: given[k] if given[k] is not None else settings.get(k, defaults[k]) for k in defaults}
        steps = window_demos(steps, **kwargs)
    if device != "cpu":
        steps = steps.to(device)
    return TensorDictReplayBuffer(storage=TensorStorage(steps, device=device),
                                  sampler=sampler if sampler is not None else RandomSampler(),
                                  writer=ImmutableDatasetWriter(), batch_size=batch_size)
