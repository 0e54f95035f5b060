"""The one mapping from the paper's 4 discrete actions (or a continuous wrench) to the
wrench commanded to the transimpedance controller."""

from __future__ import annotations

import enum
import math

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
    """

    def __init__(self, config: ActionConfig, control_timestep_s: float = 0.01):
        self.config = config
        decay = math.exp(-control_timestep_s / config.wiggle_timeconst_s)
        self._decay = decay
        self._kick = config.wiggle_torque_std_nm * math.sqrt(1.0 - decay * decay)
        self._axes = np.array([1.0, 1.0, 1.0 if config.wiggle_yaw else 0.0])
        self.wiggle = np.zeros(3)
        self._high = wrench_bounds(config)
        self._low = -self._high
        table = np.zeros((N_ACTIONS, 6))
        table[:, 2] = np.where(ACTION_PUSHES, -config.push_force_n, config.retract_force_n)
        self._base = table

    def action_spec(self) -> specs.Array:
        if self.config.mode == "discrete":
            return specs.DiscreteArray(N_ACTIONS, dtype=np.int64, name="action")
        return specs.BoundedArray((6,), np.float64, self._low, self._high, name="wrench")

    def reset(self, random: np.random.RandomState) -> None:
        """Draw the wiggle state from its stationary distribution."""
        self.wiggle = self.config.wiggle_torque_std_nm * random.standard_normal(3) * self._axes

    def __call__(self, action, random: np.random.RandomState) -> np.ndarray:
        self.wiggle = self._decay * self.wiggle + self._kick * random.standard_normal(3) * self._axes
        if self.config.mode == "wrench":
            return np.clip(np.asarray(action, dtype=np.float64).reshape(6), self._low, self._high)
        index = _action_index(action)
        wrench = self._base[index].copy()
        if ACTION_WIGGLES[index]:
            wrench[3:] = self.wiggle
        return wrench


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
