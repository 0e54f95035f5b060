"""Recording demonstrations: TorchRL rollouts of the scripted expert into a ``DemoStore``.

:func:`demo_steps` turns any TorchRL trajectory of the task (a rollout of the transformed
or the bare env) into the dataset layout; :func:`record_scripted` records headless
``ScriptedExpert`` episodes; :func:`ensure_demos` records the default 8 when a dataset is
missing (what training calls first).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Optional

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import Compose, InitTracker, StepCounter, TransformedEnv

from peg_torchrl.data.layout import FIELDS, OBSERVATION_FIELDS
from peg_torchrl.data.store import DemoDataError, DemoStore, recording

#: Number of demonstrations the paper used, and the default dataset size.
DEFAULT_N_EPISODES = 8
#: What a scripted recording stores as ``action`` (see :func:`record_scripted`).
LABELS = ("executed", "intended")
#: Where the expert module writes its action before the noise during a recording.
INTENDED_KEY = "expert_intended_action"


@dataclasses.dataclass
class EpisodeSummary:
    """What became of one recorded episode."""

    attempt: int
    seed: Optional[int]
    success: bool
    steps: int
    duration_s: float                 #: time to success, or the episode's length, s
    saved_as: Optional[int] = None    #: index in the dataset, ``None`` when not saved
    source: str = "scripted"

    def line(self) -> str:
        t = f"{self.duration_s:.2f} s"
        outcome = f"success in {t}" if self.success else f"failed after {t}"
        saved = f"saved as episode {self.saved_as}" if self.saved_as is not None else "not saved"
        return (f"{self.source} attempt {self.attempt} (seed {self.seed}): {outcome}, "
                f"{self.steps} steps, {saved}")


def episode_cell(trajectory: TensorDictBase) -> dict:
    """``{"cell": {name: value}}``, a non-ideal cell's values of the episode ``trajectory``
    ran with (:data:`~peg_torchrl.envs.cell.EPISODE_FIELDS`), for its record in ``meta.json``;
    ``{}`` for an ideal cell."""
    if "cell" not in trajectory.keys():
        return {}
    from peg_torchrl.envs.cell import EPISODE_FIELDS

    return {"cell": dict(zip(EPISODE_FIELDS, trajectory.get("cell")[0].tolist()))}


def demo_steps(trajectory: TensorDictBase, command: Optional[torch.Tensor] = None,
               action: Optional[torch.Tensor] = None) -> TensorDict:
    """One episode of a TorchRL trajectory ``[T]`` of the task in the dataset layout.

    Keeps the raw observations (root and ``"next"``), ``action``, reward and done flags;
    adds ``is_init`` (first step) when the trajectory lacks it, ``command`` (default: the
    wrench applied during each step, ``("next", "commanded_wrench")``) and ``episode``.
    ``action`` replaces the trajectory's action (e.g. labels of teleop commands).
    """
    if trajectory.batch_dims != 1:
        raise ValueError(f"trajectory of batch size {list(trajectory.batch_size)} is invalid: "
                         "expected one episode [T] (split batched rollouts first)")
    n = trajectory.batch_size[0]
    keys = [k for k in OBSERVATION_FIELDS] + [("next", k) for k in OBSERVATION_FIELDS]
    keys += ["done", "terminated", "truncated", ("next", "reward"), ("next", "done"),
             ("next", "terminated"), ("next", "truncated")]
    out = trajectory.select(*keys, strict=True).to_tensordict()
    if action is None:
        action = trajectory.get("action")
    out.set("action", torch.as_tensor(action).to(torch.int64).reshape(n, -1))
    if command is None:
        command = trajectory.get(("next", "commanded_wrench"))
    out.set("command", torch.as_tensor(command, dtype=torch.float32).reshape(n, 6))
    is_init = torch.zeros(n, 1, dtype=torch.bool)
    is_init[0] = True
    out.set("is_init", is_init)
    out.set("episode", torch.zeros(n, dtype=torch.int64))
    for key, (_, dtype) in FIELDS.items():
        if out.get(key).dtype != dtype:
            out.set(key, out.get(key).to(dtype))
    return out


def recording_env(seed: Optional[int] = None, clearance_um: Optional[float] = None,
                  task: Optional[Mapping] = None, **overrides: Any):
    """The bare TorchRL env of the task with ``InitTracker`` and ``StepCounter`` (what the
    expert module needs): raw observations only, no windows."""
    from peg_torchrl.envs import make_env

    base = make_env(seed, clearance_um=clearance_um, task=task, transforms=False, **overrides)
    return TransformedEnv(base, Compose(InitTracker(), StepCounter()))


def _base(env):
    return env.base_env if hasattr(env, "base_env") else env


def record_scripted(path, n_episodes: int = DEFAULT_N_EPISODES, *, seed: int = 0,
                    clearance_um: Optional[float] = None, task: Optional[Mapping] = None,
                    epsilon: float = 0.05, expert: Optional[Mapping] = None, only_success: bool = True,
                    max_attempts: Optional[int] = None, progress: bool | Callable = True,
                    label: str = "executed", **overrides: Any) -> list[EpisodeSummary]:
    """Record ``n_episodes`` headless ``ScriptedExpert`` episodes into the dataset at
    ``path`` (created, or appended to when it exists with the same clearance).

    Attempt ``a`` seeds the env and the expert with ``seed + a``, so every episode is
    reproducible on its own; attempts continue after the dataset's last one. The whole
    recording holds the dataset's writer lock (:func:`~peg_torchrl.data.store.recording`):
    a second recorder into the same dataset at once is refused with a
    :class:`~peg_torchrl.data.DemoDataError` naming the one recording.

    Args:
        epsilon: action noise: probability of a uniformly random action each step.
        label: the stored ``action``: ``"executed"``, the one the env ran (a random one
            where the noise fired), or ``"intended"``, the expert's own choice at that
            step before the noise (noise injection as in DART, Laskey et al. 2017: the
            noise widens the states the demos visit, the labels stay the expert's).
        expert: other :class:`~peg_torchrl.envs.ScriptedExpert` settings (times s, mm).
        only_success: keep only successful episodes (else failures are saved too).
        max_attempts: give up after this many attempts (default ``3 * n_episodes``).
        progress: ``True`` for a tqdm bar and a line per episode, or a callable that gets
            each :class:`EpisodeSummary`.
        clearance_um, task, **overrides: the task, as for :func:`peg_torchrl.envs.make_env`.
    """
    from peg_torchrl.envs import ScriptedExpert

    if n_episodes < 0:
        raise ValueError(f"n_episodes={n_episodes!r} is invalid: expected >= 0")
    if label not in LABELS:
        raise ValueError(f"label={label!r} is invalid: expected one of {LABELS}")
    max_attempts = 3 * n_episodes if max_attempts is None else max_attempts
    env = recording_env(seed, clearance_um, task, **overrides)
    config = _base(env).config
    settings = dict(expert or {})
    settings.pop("_target_", None)
    settings["epsilon"] = epsilon
    # validated before anything is written; stored whole, defaults included
    settings = dict(ScriptedExpert(**settings).settings)
    # the next attempt (its seed) is chosen and every episode appended under the writer lock
    with recording(path, "a scripted recording"):
        store = DemoStore.create(
            path, clearance_um=config.geometry.clearance_um, source="scripted",
            control_timestep_s=config.episode.control_timestep_s, task=config.to_dict(), seed=seed,
            recorder={"expert": "ScriptedExpert", "settings": settings, "only_success": only_success,
                      "label": label},
        )
        stored_label = (store.read_meta().get("recorder") or {}).get("label", "executed")
        if stored_label != label:
            raise DemoDataError(store.meta_file, "recorder.label", f"the dataset's actions are "
                                f"{stored_label!r} labels, this recording's {label!r}: record into another "
                                "directory")
        done_before = store.episodes()
        first = max((ep.get("attempt", -1) for ep in done_before), default=-1) + 1
        max_steps = int(round(config.episode.time_limit_s / config.episode.control_timestep_s)) + 1
        bar, report = _progress(progress, n_episodes, "peg-collect scripted")
        results: list[EpisodeSummary] = []
        saved = 0
        try:
            for attempt in range(first, first + max_attempts):
                if saved >= n_episodes:
                    break
                episode_seed = seed + attempt
                env.set_seed(episode_seed)
                policy = ScriptedExpert(**settings, seed=episode_seed).as_module(intended_key=INTENDED_KEY)
                with torch.no_grad():
                    rollout = env.rollout(max_steps, policy, break_when_any_done=True)
                steps = demo_steps(rollout, action=rollout.get(INTENDED_KEY) if label == "intended" else None)
                success = bool(steps.get(("next", "terminated"))[-1])
                summary = EpisodeSummary(attempt=attempt, seed=episode_seed, success=success,
                                         steps=steps.batch_size[0],
                                         duration_s=steps.batch_size[0] * config.episode.control_timestep_s)
                if success or not only_success:
                    summary.saved_as = store.append(steps, seed=episode_seed,
                                                    info={"attempt": attempt, "source": "scripted",
                                                          **episode_cell(rollout)})
                    saved += 1
                    if bar is not None:
                        bar.update(1)
                results.append(summary)
                report(summary)
        finally:
            if bar is not None:
                bar.close()
        if saved < n_episodes:
            raise RuntimeError(f"{store.path}: recorded only {saved} of {n_episodes} episodes in "
                               f"{max_attempts} attempts; raise max_attempts or check the task settings")
        return results


def _progress(progress, total: int, desc: str):
    """A tqdm bar and a reporter that prints one line per episode above it."""
    if callable(progress):
        return None, progress
    if not progress:
        return None, lambda summary: None
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="episode", disable=None)
    return bar, lambda summary: bar.write(summary.line())


def ensure_demos(path, n_episodes: int = DEFAULT_N_EPISODES, **record_kwargs: Any) -> Path:
    """Make sure ``path`` holds at least ``n_episodes`` demonstrations: record the missing
    ones with :func:`record_scripted` when the dataset is missing, empty, or a shorter
    scripted recording (e.g. an interrupted one); an existing dataset is validated, never
    overwritten. Returns ``path``. ``record_kwargs`` go to :func:`record_scripted`.

    Processes that call this on the same ``path`` at once (the jobs of a parallel sweep)
    take turns on a lock file beside the dataset: one records, the others then find the
    finished dataset."""
    path = Path(path)
    with recording(path, "a scripted recording (ensure_demos)", wait=True):
        store = DemoStore(path)
        if store.exists():
            meta = store.read_meta()
            have = len(meta["episodes"])
            if have >= n_episodes:
                if have:
                    store.read(meta)
                return store.path
            if meta["source"] != "scripted":
                raise ValueError(f"{store.path}: holds {have} {meta['source']} episodes, fewer than "
                                 f"n_episodes={n_episodes}; record more with "
                                 f"peg-collect demos={meta['source']}")
            n_episodes -= have
        record_scripted(path, n_episodes, **record_kwargs)
        return store.path

