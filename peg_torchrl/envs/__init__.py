"""The simulated peg-in-hole task: dm_control ``load``, the TorchRL ``make_env``, the
input transforms and the scripted expert; :mod:`peg_torchrl.envs.hardware` is the robot
behind the UDP link.

Names are imported on first use (PEP 562), so a process that needs only part of the
package (the controller emulator: MuJoCo without torch; the hardware link: neither) does
not pay for the rest.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "PegAction": "actions",
    "WrenchMapping": "actions",
    "CLEARANCE_PRESETS_UM": "config",
    "START_PRESETS": "config",
    "ActionConfig": "config",
    "ContactConfig": "config",
    "ControllerConfig": "config",
    "EpisodeConfig": "config",
    "GeometryConfig": "config",
    "StartConfig": "config",
    "TaskConfig": "config",
    "ScriptedExpert": "expert",
    "ScriptedExpertModule": "expert",
    "PegInHolePhysics": "physics",
    "PegInsertion": "task",
    "load": "task",
    "make_physics": "task",
    "PegInHoleEnv": "torchrl_env",
    "make_env": "torchrl_env",
    "make_transforms": "torchrl_env",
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
