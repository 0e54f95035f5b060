"""Hydra schemas of ``peg-collect`` (``conf/collect.yaml``): the demonstration sources
(``demos=scripted|teleop``) and the teleop devices (``device=keyboard|spacemouse|replay``).
The builders' schemas are generated from their signatures (their defaults)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Optional

from peg_torchrl.bounds import SEED, bounded
from peg_torchrl.collection.devices import CONTROLS, DEFAULT_BINDINGS, KeyboardDevice, SpaceMouseDevice
from peg_torchrl.collection.labels import WrenchLabeller
from peg_torchrl.collection.record import LABELS
from peg_torchrl.collection.teleop import CommandMapping
from peg_torchrl.envs.expert import ExpertConfig
from peg_torchrl.schema import signature_config

#: Teleop device axes -> wrench (N, N·m).
CommandMappingConfig = signature_config(CommandMapping, name="CommandMappingConfig",
                                        path="peg_torchrl.collection.teleop.CommandMapping")
#: Wrench command -> one of the 4 actions (the control period comes from the env).
LabellerConfig = signature_config(WrenchLabeller, name="LabellerConfig",
                                  path="peg_torchrl.collection.WrenchLabeller",
                                  exclude=("control_timestep_s",))
#: Control -> key (a GLFW key name such as ``LEFT``, ``F12``, ``KP_4``, or one character);
#: ``null`` unbinds. The defaults are :data:`~peg_torchrl.collection.devices.DEFAULT_BINDINGS`.
KeyBindingsConfig = dataclasses.make_dataclass(
    "KeyBindingsConfig", [(c, Optional[str], field(default=DEFAULT_BINDINGS.get(c))) for c in CONTROLS])
KeyBindingsConfig.__module__ = __name__


@dataclass
class ScriptedDemosConfig:
    """``demos=scripted``: headless :class:`~peg_torchrl.envs.ScriptedExpert` episodes;
    ``expert.epsilon`` is the action noise (probability of a random action per step);
    ``label`` the stored action: ``executed`` (what the env ran) or ``intended`` (the
    expert's choice before the noise, as in DART)."""

    source: str = "scripted"
    path: str = "data/demos/scripted"
    expert: ExpertConfig = field(default_factory=ExpertConfig)  # conf/demos/scripted.yaml: epsilon 0.05
    label: str = bounded("executed", choices=LABELS)
    only_success: bool = True
    max_attempts: Optional[int] = None
    verify: bool = True  # check the files' SHA-256 at load (false: read a dataset known to be altered)


@dataclass
class TeleopDemosConfig:
    """``demos=teleop``: a person drives the peg in MuJoCo's viewer at 100 Hz."""

    source: str = "teleop"
    path: str = "data/demos/teleop"
    save_failures: bool = False
    realtime: bool = True
    viewer: bool = True
    max_ticks: Optional[int] = None
    mapping: CommandMappingConfig = field(default_factory=CommandMappingConfig)
    labeller: LabellerConfig = field(default_factory=LabellerConfig)
    verify: bool = True  # check the files' SHA-256 at load


KeyboardDeviceConfig = signature_config(
    KeyboardDevice, name="KeyboardDeviceConfig", path="peg_torchrl.collection.devices.KeyboardDevice",
    fields=("step", "return_time_s", "bindings"), types={"bindings": KeyBindingsConfig},
    doc="``device=keyboard``: :class:`~peg_torchrl.collection.devices.KeyboardDevice` (``step``: a fraction "
        "of full scale per press; ``return_time_s``: s, ``null`` keeps axes put).")
SpaceMouseDeviceConfig = signature_config(
    SpaceMouseDevice, name="SpaceMouseDeviceConfig", path="peg_torchrl.collection.devices.SpaceMouseDevice",
    doc="``device=spacemouse``: :class:`~peg_torchrl.collection.devices.SpaceMouseDevice`.")


@dataclass
class ReplayDeviceConfig:
    """``device=replay``: replays the commands of episode ``episode`` of dataset ``path``
    (converted to axes with ``demos.mapping``)."""

    _target_: str = "peg_torchrl.collection.devices.ReplayDevice.from_dataset"
    path: str = "???"
    episode: int = 0


@dataclass
class CollectConfig:
    """``peg-collect``: record demonstrations (``n_episodes=0`` records none), then
    optionally plot one (``plot=true``, episode ``plot_episode``)."""

    env: Any = None
    demos: Any = None
    device: Any = None
    n_episodes: int = bounded(8, ge=0, integer=True, unit="episodes", note="0: record none")
    seed: int = bounded(0, **SEED)
    plot: bool = False
    plot_episode: int = -1
    output: str = "collect.json"
