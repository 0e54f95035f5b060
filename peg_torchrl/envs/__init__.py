"""The peg-in-hole task: its contract (:mod:`~peg_torchrl.envs.contract`: episode rules,
observations, seed streams; :mod:`~peg_torchrl.envs.config`: :class:`TaskConfig` and the
simulator's :class:`SimTaskConfig`), the dm_control ``load``, the TorchRL ``make_env``,
the input transforms, the scripted expert and the non-ideal cell
(:mod:`~peg_torchrl.envs.cell`); :mod:`peg_torchrl.envs.hardware` is the
same task on the robot behind the UDP link (:mod:`peg_torchrl.robot`).

Names are imported on first use (PEP 562) for import cost, not to break a cycle: the
controller emulator imports the dm_control task from here and needs MuJoCo but not torch.
"""

from __future__ import annotations

import importlib

from peg_torchrl.headless import choose_offscreen_backend

choose_offscreen_backend()  # before dm_control is imported: no GLFW probing without a display

_EXPORTS = {
    "PegAction": "actions",
    "CellModel": "cell",
    "RandomizeConfig": "cell",
    "ROBOT_PRESETS": "cell",
    "RobotModelConfig": "cell",
    "WrenchMapping": "actions",
    "CLEARANCE_PRESETS_UM": "config",
    "START_PRESETS": "config",
    "ActionConfig": "config",
    "ContactConfig": "config",
    "ControllerConfig": "config",
    "EpisodeConfig": "config",
    "GeometryConfig": "config",
    "StartConfig": "config",
    "SimTaskConfig": "config",
    "TaskConfig": "config",
    "EpisodeRules": "contract",
    "RAW_KEYS": "contract",
    "RAW_OBS_SHAPES": "contract",
    "ScriptedExpert": "expert",
    "ScriptedExpertModule": "expert",
    "PegInHolePhysics": "physics",
    "PegInHoleSimulations": "simulations",
    "PegInsertion": "task",
    "load": "task",
    "make_physics": "task",
    "PegInHoleEnv": "torchrl_env",
    "make_env": "torchrl_env",
    "make_transforms": "transforms",
    "PreviousAction": "transforms",
    "WindowNorm": "transforms",
    "action_history": "transforms",
    "windowed_layer_norm": "transforms",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
