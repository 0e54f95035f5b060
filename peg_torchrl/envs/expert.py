"""``ScriptedExpert``: a stall-triggered wiggle policy that uses only the paper's 4 actions.

Push down (action 1). When the tip has moved less than ``stall_progress_mm`` over the
last ``stall_window_s`` the peg is stuck: back off while wiggling (action 2) for
``backoff_s``, then push while wiggling (action 0); return to a plain push
``calm_after_s`` after the last stall. This is what the paper's trained policy ends up
doing ("wiggle with a downward force is turned on whenever the peg is stuck").

``act(time_step)`` drives the raw dm_control env; :meth:`ScriptedExpert.as_module`
returns a TensorDict policy for the TorchRL env (one expert state per batch element,
reset by the ``is_init`` flag of torchrl's ``InitTracker``).
"""

from __future__ import annotations

import collections
from typing import Optional

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from peg_torchrl.envs.actions import N_ACTIONS, PegAction
from peg_torchrl.schema import signature_config


class ScriptedExpert:
    """Stall-triggered wiggle expert (see module docstring). Times in s, lengths in mm.

    Args:
        epsilon: probability of replacing the chosen action by a uniformly random one
            (makes demonstrations differ), drawn from ``seed``'s RNG.
    """

    def __init__(
        self,
        stall_window_s: float = 0.15,
        stall_progress_mm: float = 0.02,
        backoff_s: float = 0.3,
        calm_after_s: float = 1.0,
        control_timestep_s: float = 0.01,
        epsilon: float = 0.0,
        seed: Optional[int] = None,
    ):
        for name, value in (("stall_window_s", stall_window_s), ("backoff_s", backoff_s),
                            ("calm_after_s", calm_after_s), ("control_timestep_s", control_timestep_s)):
            if value <= 0:
                raise ValueError(f"{name}={value!r} is invalid: expected > 0 s")
        if stall_progress_mm <= 0:
            raise ValueError(f"stall_progress_mm={stall_progress_mm!r} is invalid: expected > 0 mm")
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon={epsilon!r} is invalid: expected a probability in [0, 1]")
        self.settings = dict(stall_window_s=stall_window_s, stall_progress_mm=stall_progress_mm,
                             backoff_s=backoff_s, calm_after_s=calm_after_s,
                             control_timestep_s=control_timestep_s, epsilon=epsilon)
        self.window = max(1, int(round(stall_window_s / control_timestep_s)))
        self.progress_mm = stall_progress_mm
        self.backoff_steps = int(round(backoff_s / control_timestep_s))
        self.calm_steps = int(round(calm_after_s / control_timestep_s))
        self.epsilon = epsilon
        self._rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        self._z: collections.deque = collections.deque(maxlen=self.window + 1)
        self._step = 0
        self._phase = PegAction.PUSH
        self._last_stall = 0
        self.intended_action = int(PegAction.PUSH)

    def act_on_z(self, z_mm: float) -> int:
        """Next action from the tip height z (mm, hole frame) observed now."""
        step = self._step
        self._step += 1
        self._z.append(z_mm)
        since_stall = step - self._last_stall
        if self._phase == PegAction.WIGGLE and since_stall >= self.backoff_steps:
            self._phase = PegAction.PUSH_WIGGLE
            self._z.clear()  # progress is measured from the end of the back-off
            self._z.append(z_mm)
        if self._phase != PegAction.WIGGLE:
            stalled = len(self._z) > self.window and self._z[0] - self._z[-1] < self.progress_mm
            if stalled:
                self._last_stall = step
                self._phase = PegAction.WIGGLE if self.backoff_steps else PegAction.PUSH_WIGGLE
                self._z.clear()
                self._z.append(z_mm)
            elif self._phase == PegAction.PUSH_WIGGLE and since_stall >= self.calm_steps:
                self._phase = PegAction.PUSH
        #: the action the rule chose at this step, before the ``epsilon`` noise
        self.intended_action = int(self._phase)
        if self.epsilon > 0 and self._rng.random() < self.epsilon:
            return int(self._rng.integers(N_ACTIONS))
        return self.intended_action

    def act(self, time_step) -> int:
        """Action for a dm_control ``TimeStep`` of the peg-in-hole task."""
        if time_step.first():
            self.reset()
        return self.act_on_z(float(time_step.observation["pose"][2]))

    def as_module(self, pose_key="pose", action_key="action", init_key="is_init",
                  one_hot: bool = True, intended_key=None) -> ScriptedExpertModule:
        """A TensorDict policy around copies of this expert's settings."""
        return ScriptedExpertModule(self, pose_key, action_key, init_key, one_hot, intended_key)


class ScriptedExpertModule(TensorDictModuleBase):
    """TensorDict form of :class:`ScriptedExpert`: reads ``pose`` (raw, mm) and ``is_init``
    and writes ``action`` (one-hot by default, as the TorchRL env expects); with
    ``intended_key`` also the action the rule chose before the ``epsilon`` noise (the
    label of a noise-injected demonstration)."""

    def __init__(self, expert: ScriptedExpert, pose_key="pose", action_key="action",
                 init_key="is_init", one_hot: bool = True, intended_key=None):
        super().__init__()
        self.expert = expert
        self.in_keys = [pose_key, init_key]
        self.out_keys = [action_key] + ([intended_key] if intended_key is not None else [])
        self.one_hot = one_hot
        self._experts: list[ScriptedExpert] = []

    def _expert(self, i: int) -> ScriptedExpert:
        """The expert state of batch element ``i``: the given expert for element 0, fresh
        copies of its settings (with RNG streams drawn from its RNG) for the others."""
        while len(self._experts) <= i:
            if not self._experts:
                expert = self.expert
            else:
                seed = int(self.expert._rng.integers(2**32))
                expert = ScriptedExpert(**self.expert.settings, seed=seed)
            self._experts.append(expert)
        return self._experts[i]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pose_key, init_key = self.in_keys
        z = tensordict.get(pose_key)[..., 2].reshape(-1)
        init = tensordict.get(init_key, None)
        init = torch.ones_like(z, dtype=torch.bool) if init is None else init.reshape(-1)
        actions, intended = [], []
        for i in range(z.numel()):
            expert = self._expert(i)
            if bool(init[i]):
                expert.reset()
            actions.append(expert.act_on_z(float(z[i])))
            intended.append(expert.intended_action)
        for key, chosen in zip(self.out_keys, (actions, intended)):
            index = torch.tensor(chosen, dtype=torch.long).reshape(tensordict.batch_size)
            tensordict.set(key, torch.nn.functional.one_hot(index, N_ACTIONS) if self.one_hot else index)
        return tensordict


#: ``expert``/``demos.expert``: :class:`ScriptedExpert` (times s, lengths mm; its defaults).
ExpertConfig = signature_config(
    ScriptedExpert, name="ExpertConfig", path="peg_torchrl.envs.ScriptedExpert",
    fields=("stall_window_s", "stall_progress_mm", "backoff_s", "calm_after_s", "epsilon"))
