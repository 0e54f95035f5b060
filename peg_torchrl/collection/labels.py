"""``WrenchLabeller``: continuous wrench commands -> the paper's 4 discrete actions.

A command ``[Fx, Fy, Fz (N), Mx, My, Mz (N·m)]`` "pushes" when its downward force ``-Fz``
reaches ``push_threshold_n``, and "wiggles" when a lateral force ``|Fx|, |Fy|`` exceeds
``wiggle_force_threshold_n`` or a torque ``|Mx|, |My|, |Mz|`` exceeds
``wiggle_torque_threshold_nm``. A person's wiggle crosses zero on every swing, so a wiggle
is held for ``hold_s`` after the last step above threshold. The action index comes from
the env's own tables (``ACTION_PUSHES``, ``ACTION_WIGGLES``), so labels always mean what
the env does with them.
"""

from __future__ import annotations

import numpy as np
import torch

from peg_torchrl.envs.actions import ACTION_PUSHES, ACTION_WIGGLES, N_ACTIONS

#: ``_INDEX[push, wiggle]`` -> action index, from the env's action tables.
_INDEX = np.zeros((2, 2), dtype=np.int64)
for _i in range(N_ACTIONS):
    _INDEX[int(ACTION_PUSHES[_i]), int(ACTION_WIGGLES[_i])] = _i


def action_index(push: bool, wiggle: bool) -> int:
    """The action that pushes down (or not) and wiggles (or not)."""
    return int(_INDEX[int(bool(push)), int(bool(wiggle))])


class WrenchLabeller:
    """Label wrench commands with action indices (see the module docstring).

    Args:
        push_threshold_n: downward force (N, > 0) from which a command pushes.
        wiggle_force_threshold_n: lateral force (N) above which a command wiggles.
        wiggle_torque_threshold_nm: roll/pitch/yaw torque (N·m) above which it wiggles.
        hold_s: how long (s) a wiggle label is held after the last step above threshold.
        control_timestep_s: time between commands (s).

    Example:
        >>> WrenchLabeller().label([[0, 0, -10, 0, 0, 0], [0, 0, -10, 0.03, 0, 0]]).tolist()
        [1, 0]
    """

    def __init__(self, push_threshold_n: float = 2.0, wiggle_force_threshold_n: float = 0.5,
                 wiggle_torque_threshold_nm: float = 0.005, hold_s: float = 0.1,
                 control_timestep_s: float = 0.01):
        for name, value in (("push_threshold_n", push_threshold_n),
                            ("wiggle_force_threshold_n", wiggle_force_threshold_n),
                            ("wiggle_torque_threshold_nm", wiggle_torque_threshold_nm),
                            ("control_timestep_s", control_timestep_s)):
            if not value > 0:
                raise ValueError(f"{name}={value!r} is invalid: expected > 0")
        if not hold_s >= 0:
            raise ValueError(f"hold_s={hold_s!r} is invalid: expected >= 0 s")
        self.push_threshold_n = float(push_threshold_n)
        self.wiggle_force_threshold_n = float(wiggle_force_threshold_n)
        self.wiggle_torque_threshold_nm = float(wiggle_torque_threshold_nm)
        self.hold_s = float(hold_s)
        self.control_timestep_s = float(control_timestep_s)
        self.hold_steps = int(round(hold_s / control_timestep_s))
        self.reset()

    def settings(self) -> dict:
        return dict(push_threshold_n=self.push_threshold_n,
                    wiggle_force_threshold_n=self.wiggle_force_threshold_n,
                    wiggle_torque_threshold_nm=self.wiggle_torque_threshold_nm,
                    hold_s=self.hold_s, control_timestep_s=self.control_timestep_s)

    def reset(self) -> None:
        """Start a new episode (forget the held wiggle)."""
        self._since_wiggle = None

    def pushes(self, command) -> bool:
        return bool(-float(command[2]) >= self.push_threshold_n)

    def wiggles_now(self, command) -> bool:
        c = np.asarray(command, dtype=np.float64)
        return bool(np.abs(c[:2]).max() > self.wiggle_force_threshold_n
                    or np.abs(c[3:6]).max() > self.wiggle_torque_threshold_nm)

    def __call__(self, command) -> int:
        """Label of the next command of the episode (streaming, keeps the wiggle hold)."""
        c = np.asarray(command, dtype=np.float64).reshape(-1)
        if c.shape != (6,) or not np.isfinite(c).all():
            raise ValueError(f"command={c.tolist()} is invalid: expected 6 finite numbers "
                             "[Fx, Fy, Fz (N), Mx, My, Mz (N·m)]")
        if self.wiggles_now(c):
            self._since_wiggle = 0
        elif self._since_wiggle is not None:
            self._since_wiggle += 1
        wiggle = self._since_wiggle is not None and self._since_wiggle <= self.hold_steps
        return action_index(self.pushes(c), wiggle)

    def label(self, commands) -> np.ndarray:
        """Labels ``[T]`` (int64) of one episode's commands ``[T, 6]``, from a fresh state."""
        commands = np.asarray(commands, dtype=np.float64)
        if commands.ndim != 2 or commands.shape[1] != 6:
            raise ValueError(f"commands of shape {list(commands.shape)} are invalid: expected [T, 6]")
        self.reset()
        return np.array([self(c) for c in commands], dtype=np.int64)

    def one_hot(self, commands) -> torch.Tensor:
        """Labels of one episode as one-hot ``[T, 4]`` int64 (the env's action layout)."""
        labels = torch.from_numpy(self.label(commands))
        return torch.nn.functional.one_hot(labels, N_ACTIONS).to(torch.int64)
