"""The simulated peg-in-hole task: dm_control ``load``, the TorchRL ``make_env``, the
input transforms and the scripted expert."""

from peg_torchrl.envs.actions import PegAction, WrenchMapping
from peg_torchrl.envs.config import (
    CLEARANCE_PRESETS_UM,
    START_PRESETS,
    ActionConfig,
    ContactConfig,
    ControllerConfig,
    EpisodeConfig,
    GeometryConfig,
    StartConfig,
    TaskConfig,
)
from peg_torchrl.envs.expert import ScriptedExpert, ScriptedExpertModule
from peg_torchrl.envs.physics import PegInHolePhysics
from peg_torchrl.envs.task import PegInsertion, load, make_physics
from peg_torchrl.envs.torchrl_env import PegInHoleEnv, make_env, make_transforms
from peg_torchrl.envs.transforms import PreviousAction, WindowNorm, action_history, windowed_layer_norm

__all__ = [
    "CLEARANCE_PRESETS_UM",
    "START_PRESETS",
    "ActionConfig",
    "ContactConfig",
    "ControllerConfig",
    "EpisodeConfig",
    "GeometryConfig",
    "PegAction",
    "PegInHoleEnv",
    "PegInHolePhysics",
    "PegInsertion",
    "PreviousAction",
    "ScriptedExpert",
    "ScriptedExpertModule",
    "StartConfig",
    "TaskConfig",
    "WindowNorm",
    "WrenchMapping",
    "action_history",
    "load",
    "make_env",
    "make_physics",
    "make_transforms",
    "windowed_layer_norm",
]
