"""The paper's input pipeline as TorchRL transforms: a windowed LayerNorm over the last T
steps and the history of previous actions.

Both are compositions of torchrl's own ``CatTensors``/``UnsqueezeTransform``/``CatFrames``/
``LastAction`` with one transform of ours, :class:`WindowNorm`, so they run online on an
env (reset-aware) and offline on a stored trajectory tensordict (``transform(td)`` on a
``[time]``-shaped tensordict with ``("next", ...)`` entries and ``done`` flags), which is
what lets demonstrations be stored raw and windowed at load time.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import (
    CatFrames,
    CatTensors,
    Compose,
    InitTracker,
    LastAction,
    RewardSum,
    StepCounter,
    Transform,
    UnsqueezeTransform,
)

#: Default window length (steps at 100 Hz): 0.16 s spans the 0.15 s over which a stall
#: (no progress) is visible, and the 0.2 s correlation time of the wiggle torques.
DEFAULT_WINDOW = 16
DEFAULT_EPS = 0.1
DEFAULT_HISTORY = 4


class WindowNorm(Transform):
    """Normalise a window ``[..., T, D]`` per feature over its time dimension.

    ``out = (x - mean_T(x)) / (eps + std_T(x))`` with the population std (ddof = 0): the
    paper's LayerNorm with a large ``eps`` (0.1 by default) so a feature that barely moves
    maps to ≈ 0 instead of amplified noise.
    """

    def __init__(self, in_keys: Sequence, out_keys: Sequence | None = None,
                 eps: float = DEFAULT_EPS, time_dim: int = -2):
        if eps <= 0:
            raise ValueError(f"eps={eps!r} is invalid: expected > 0")
        if time_dim >= 0:
            raise ValueError(f"time_dim={time_dim!r} is invalid: expected a negative dim")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.eps = float(eps)
        self.time_dim = time_dim

    def _apply_transform(self, window: torch.Tensor) -> torch.Tensor:
        window = window.to(torch.get_default_dtype()) if not window.is_floating_point() else window
        std, mean = torch.std_mean(window, dim=self.time_dim, keepdim=True, correction=0)
        return (window - mean) / (self.eps + std)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            spec = observation_spec[in_key]
            dtype = spec.dtype if spec.dtype.is_floating_point else torch.get_default_dtype()
            observation_spec[out_key] = Unbounded(spec.shape, dtype=dtype, device=spec.device)
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(in_keys={self.in_keys}, out_keys={self.out_keys}, eps={self.eps})"


class PreviousAction(LastAction):
    """torchrl's ``LastAction`` (online: the action of step t becomes ``out_key`` at
    t + 1, zeros after a reset) with an offline path: called on a stored trajectory
    ``[..., time]`` it shifts ``action`` by one step within each episode (episode starts
    from ``is_init`` when stored, else after ``("next", "done")``) and writes both
    ``out_key`` and ``("next", out_key)``."""

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            action = tensordict.get(in_key)
            start = tensordict.get("is_init", None)
            if start is None:
                done = tensordict.get(("next", "done"))
                start = torch.ones_like(done)
                start[..., 1:, :] = done[..., :-1, :]
            previous = torch.zeros_like(action)
            previous[..., 1:, :] = action[..., :-1, :]
            previous = torch.where(start, torch.zeros_like(previous), previous)
            tensordict.set(out_key, previous)
            tensordict.set(("next", out_key), action.clone())
        return tensordict


def _keys(key, offline: bool) -> list:
    return [key, ("next", key)] if offline else [key]


def windowed_layer_norm(
    in_keys: Sequence[str] = ("pose", "wrench"),
    out_key: str = "observation",
    window: int = DEFAULT_WINDOW,
    eps: float = DEFAULT_EPS,
    raw_window_key: str | None = None,
    offline: bool = False,
) -> Compose:
    """Concatenate ``in_keys`` into ``[D]`` features, stack the last ``window`` steps into
    ``[window, D]`` (the first frame repeated right after a reset, as ``CatFrames``
    pads), and normalise per feature over time into ``out_key``.

    ``raw_window_key`` (default ``out_key + "_raw"``) keeps the unnormalised window.
    ``offline=True`` builds the same chain for a stored trajectory (root and ``"next"``).
    """
    return Compose(*windowed_layer_norm_steps(in_keys, out_key, window, eps, raw_window_key, offline))


def windowed_layer_norm_steps(in_keys=("pose", "wrench"), out_key="observation",
                              window=DEFAULT_WINDOW, eps=DEFAULT_EPS, raw_window_key=None,
                              offline=False) -> list[Transform]:
    """The transforms of :func:`windowed_layer_norm` as a list (to put in a larger Compose)."""
    if window < 2:
        raise ValueError(f"window={window!r} is invalid: expected >= 2 steps (std over 1 step is 0)")
    raw = raw_window_key or f"{out_key}_raw"
    cats = [CatTensors(in_keys=list(in_keys), out_key=raw, del_keys=False)]
    if offline:
        cats.append(CatTensors(in_keys=[("next", k) for k in in_keys], out_key=("next", raw),
                               del_keys=False))
    raws = _keys(raw, offline)
    return [
        *cats,
        UnsqueezeTransform(-2, in_keys=raws, out_keys=raws),
        CatFrames(N=window, dim=-2, in_keys=raws, out_keys=raws),
        WindowNorm(in_keys=raws, out_keys=_keys(out_key, offline), eps=eps),
    ]


def action_history(
    history: int = DEFAULT_HISTORY,
    action_key: str = "action",
    out_key: str = "action_history",
    offline: bool = False,
) -> Compose:
    """The previous ``history`` actions as a ``[history, n]`` stack of one-hots (oldest
    first, most recent last); all zeros before the first action of an episode."""
    return Compose(*action_history_steps(history, action_key, out_key, offline))


def action_history_steps(history=DEFAULT_HISTORY, action_key="action", out_key="action_history",
                         offline=False) -> list[Transform]:
    """The transforms of :func:`action_history` as a list (to put in a larger Compose)."""
    if history < 1:
        raise ValueError(f"history={history!r} is invalid: expected >= 1")
    keys = _keys(out_key, offline)
    return [
        PreviousAction(in_keys=[action_key], out_keys=[out_key]),
        UnsqueezeTransform(-2, in_keys=keys, out_keys=keys),
        CatFrames(N=history, dim=-2, in_keys=keys, out_keys=keys),
    ]


def make_transforms(
    window: int = DEFAULT_WINDOW,
    eps: float = DEFAULT_EPS,
    history: int = DEFAULT_HISTORY,
    obs_keys: Sequence[str] = ("pose", "wrench"),
    discrete: bool = True,
    offline: bool = False,
) -> Compose:
    """The transforms :func:`~peg_torchrl.envs.make_env` (and the robot env) put on the raw env.

    Output keys: ``observation`` [window, D] (windowed LayerNorm of ``obs_keys``),
    ``observation_raw`` [window, D], ``action_history`` [history, 4] (discrete actions
    only), and online only ``step_count``, ``is_init``, ``episode_reward``.

    ``offline=True`` returns the same windowing for a stored raw trajectory
    (``[..., time]`` with ``("next", ...)`` entries and ``done`` flags): applied to a raw
    rollout it reproduces what the env computed online, so demonstrations are stored raw.
    """
    transforms = [] if offline else [InitTracker(), StepCounter(), RewardSum()]
    if discrete and history > 0:
        transforms += action_history_steps(history, offline=offline)
    transforms += windowed_layer_norm_steps(obs_keys, "observation", window, eps, offline=offline)
    # One flat Compose: each nesting level costs ~30 µs per step call.
    return Compose(*transforms)
