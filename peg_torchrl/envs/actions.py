"""The one mapping from the paper's 4 discrete actions (or a continuous wrench) to the
wrench commanded to the transimpedance controller."""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from typing import Optional

import numpy as np
from dm_env import specs

from peg_torchrl.envs.config import ActionConfig
from peg_torchrl.envs.contract import wrench_bounds


class PegAction(enum.IntEnum):
    """The paper's action indices."""

    PUSH_WIGGLE = 0  #: downward force with wiggle
    PUSH = 1  #: downward force without wiggle
    WIGGLE = 2  #: wiggle without downward force
    IDLE = 3  #: no wiggle and no downward force


N_ACTIONS = len(PegAction)
#: Per action index: does it push down, does it wiggle.
ACTION_PUSHES = np.array([True, True, False, False])
ACTION_WIGGLES = np.array([True, False, True, False])


class WrenchMapping:
    """Maps an action to a commanded wrench [Fx, Fy, Fz (N), Mx, My, Mz (N·m)].

    The wiggle torques follow an Ornstein-Uhlenbeck process advanced once per control
    step from the caller's RNG whatever the action, so two policies on the same seed see
    the same wiggle sequence. Discrete actions: z force ``-push_force_n`` when pushing,
    ``+retract_force_n`` otherwise; wiggle torques on roll, pitch (and yaw) when wiggling.
    In ``mode="wrench"`` the action is the wrench itself, clipped to the limits.

    ``n``: ``None`` maps the action of one simulation; an int holds the wiggle state of
    ``n`` simulations (``wiggle`` is then ``(n, 3)``) and :meth:`reset_many` /
    :meth:`map_many` take one RNG per simulation, with the same arithmetic.
    """

    def __init__(self, config: ActionConfig, control_timestep_s: float = 0.01, n: Optional[int] = None):
        self.config = config
        decay = math.exp(-control_timestep_s / config.wiggle_timeconst_s)
        self._decay = decay
        self._kick = config.wiggle_torque_std_nm * math.sqrt(1.0 - decay * decay)
        self._axes = np.array([1.0, 1.0, 1.0 if config.wiggle_yaw else 0.0])
        self.wiggle = np.zeros(3 if n is None else (n, 3))
        self._high = wrench_bounds(config)
        self._low = -self._high
        table = np.zeros((N_ACTIONS, 6))
        table[:, 2] = np.where(ACTION_PUSHES, -config.push_force_n, config.retract_force_n)
        self._base = table

    def action_spec(self) -> specs.Array:
        if self.config.mode == "discrete":
            return specs.DiscreteArray(N_ACTIONS, dtype=np.int64, name="action")
        return specs.BoundedArray((6,), np.float64, self._low, self._high, name="wrench")

    # --- the arithmetic, on one row (3,) or on rows (k, 3) --------------------------------
    def _stationary(self, noise: np.ndarray) -> np.ndarray:
        return self.config.wiggle_torque_std_nm * noise * self._axes

    def _advance(self, wiggle: np.ndarray, noise: np.ndarray) -> np.ndarray:
        return self._decay * wiggle + self._kick * noise * self._axes

    # --- one simulation ---------------------------------------------------------------------
    def reset(self, random: np.random.RandomState) -> None:
        """Draw the wiggle state from its stationary distribution."""
        self.wiggle = self._stationary(random.standard_normal(3))

    def __call__(self, action, random: np.random.RandomState) -> np.ndarray:
        self.wiggle = self._advance(self.wiggle, random.standard_normal(3))
        if self.config.mode == "wrench":
            return np.clip(np.asarray(action, dtype=np.float64).reshape(6), self._low, self._high)
        index = _action_index(action)
        wrench = self._base[index].copy()
        if ACTION_WIGGLES[index]:
            wrench[3:] = self.wiggle
        return wrench

    # --- n simulations ----------------------------------------------------------------------
    def reset_many(self, randoms: Sequence[np.random.RandomState], ids: np.ndarray) -> None:
        """:meth:`reset` of simulations ``ids``, simulation ``ids[j]`` drawing from ``randoms[j]``."""
        self.wiggle[ids] = self._stationary(_draw(randoms))

    def map_many(self, actions: np.ndarray, randoms: Sequence[np.random.RandomState],
                 ids: np.ndarray) -> np.ndarray:
        """The wrenches ``(k, 6)`` of simulations ``ids`` (k of them): ``actions`` are action
        indices ``(k,)`` (discrete) or wrenches ``(k, 6)``; ``randoms[j]`` is the RNG of
        simulation ``ids[j]``."""
        wiggle = self._advance(self.wiggle[ids], _draw(randoms))
        self.wiggle[ids] = wiggle
        if self.config.mode == "wrench":
            return np.clip(np.asarray(actions, dtype=np.float64).reshape(-1, 6), self._low, self._high)
        index = np.asarray(actions).reshape(-1)
        if index.size and (index.min() < 0 or index.max() >= N_ACTIONS):
            bad = index[(index < 0) | (index >= N_ACTIONS)][0]
            raise ValueError(f"action={int(bad)} is invalid: expected an index in 0..{N_ACTIONS - 1}")
        wrench = self._base[index]
        wiggles = ACTION_WIGGLES[index]
        wrench[wiggles, 3:] = wiggle[wiggles]
        return wrench


def _draw(randoms: Sequence[np.random.RandomState]) -> np.ndarray:
    """One standard normal 3-vector from each RNG, ``(k, 3)``."""
    return np.array([r.standard_normal(3) for r in randoms]).reshape(-1, 3)


def _action_index(action) -> int:
    a = np.asarray(action)
    if a.ndim > 0 and a.size == N_ACTIONS:  # one-hot
        index = int(a.argmax())
    elif a.size == 1:
        index = int(a.reshape(()))
    else:
        raise ValueError(f"action={action!r} is invalid: expected an index in 0..3 or a one-hot of 4")
    if not 0 <= index < N_ACTIONS:
        raise ValueError(f"action={index} is invalid: expected an index in 0..{N_ACTIONS - 1}")
    return index
