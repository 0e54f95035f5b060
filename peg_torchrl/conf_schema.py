"""Hydra structured-config schemas, registered in the ConfigStore.

One dataclass per config group choice (``env=sim`` ...), so that a typo or a wrong type in
an override fails at composition with Hydra's own message. The YAML files in ``conf/``
extend these schemas (``defaults: [<name>_schema]``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore

from peg_torchrl.envs.config import TaskConfig
from peg_torchrl.envs.transforms import DEFAULT_EPS, DEFAULT_HISTORY, DEFAULT_WINDOW


@dataclass
class SimEnvConfig:
    """``env=sim``: arguments of :func:`peg_torchrl.envs.make_env`."""

    _target_: str = "peg_torchrl.envs.make_env"
    clearance_um: Optional[float] = None
    task: TaskConfig = field(default_factory=TaskConfig)
    num_envs: Optional[int] = None
    window: int = DEFAULT_WINDOW
    eps: float = DEFAULT_EPS
    history: int = DEFAULT_HISTORY
    obs_keys: list[str] = field(default_factory=lambda: ["pose", "wrench"])


@dataclass
class ExpertConfig:
    """Arguments of :class:`peg_torchrl.envs.ScriptedExpert` (times s, lengths mm)."""

    _target_: str = "peg_torchrl.envs.ScriptedExpert"
    stall_window_s: float = 0.15
    stall_progress_mm: float = 0.02
    backoff_s: float = 0.3
    calm_after_s: float = 1.0
    epsilon: float = 0.0


@dataclass
class EvalConfig:
    """``peg-eval``: run a policy for ``n_episodes`` and report success and insertion time."""

    env: Any = None
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    policy: str = "scripted"
    n_episodes: int = 20
    seed: int = 0
    output: str = "eval.json"


# --- networks (peg_torchrl.modules) and losses (peg_torchrl.objectives) -----------------
# Partial calls: the builders take the env's specs, the losses take the networks, e.g.
#   actor = instantiate(cfg.model.policy)(env.observation_spec, env.action_spec)


@dataclass
class ConvPolicyConfig:
    """The paper's generator: :func:`peg_torchrl.modules.make_conv_actor` (steps, widths)."""

    _target_: str = "peg_torchrl.modules.make_conv_actor"
    _partial_: bool = True
    channels: list[int] = field(default_factory=lambda: [32])
    kernel_size: int = 5
    hidden: list[int] = field(default_factory=lambda: [64, 64])
    activation: str = "tanh"
    distribution: str = "auto"


@dataclass
class MLPPolicyConfig:
    """The MLP baseline over the flattened window: :func:`peg_torchrl.modules.make_mlp_actor`."""

    _target_: str = "peg_torchrl.modules.make_mlp_actor"
    _partial_: bool = True
    hidden: list[int] = field(default_factory=lambda: [64, 64])
    activation: str = "tanh"
    distribution: str = "auto"


@dataclass
class ValueConfig:
    """The PPO critic: :func:`peg_torchrl.modules.make_value_operator`."""

    _target_: str = "peg_torchrl.modules.make_value_operator"
    _partial_: bool = True
    hidden: list[int] = field(default_factory=lambda: [64, 64])
    activation: str = "tanh"


@dataclass
class ConvModelConfig:
    """``model=conv``: the paper's policy and a critic."""

    policy: ConvPolicyConfig = field(default_factory=ConvPolicyConfig)
    value: ValueConfig = field(default_factory=ValueConfig)


@dataclass
class MLPModelConfig:
    """``model=mlp``: the MLP baseline policy and a critic."""

    policy: MLPPolicyConfig = field(default_factory=MLPPolicyConfig)
    value: ValueConfig = field(default_factory=ValueConfig)


@dataclass
class DiscriminatorConfig:
    """``discriminator=mlp``: :func:`peg_torchrl.modules.make_discriminator`."""

    _target_: str = "peg_torchrl.modules.make_discriminator"
    _partial_: bool = True
    hidden: list[int] = field(default_factory=lambda: [64, 64])
    activation: str = "tanh"
    spectral_norm: bool = False
    absorbing: bool = False


@dataclass
class DiscriminatorLossConfig:
    """:class:`peg_torchrl.objectives.DiscriminatorLoss` (call with the discriminator)."""

    _target_: str = "peg_torchrl.objectives.DiscriminatorLoss"
    _partial_: bool = True
    batch_size: Optional[int] = None
    gradient_penalty: float = 0.0
    label_smoothing: float = 0.0


@dataclass
class DiscriminatorRewardConfig:
    """:class:`peg_torchrl.objectives.DiscriminatorReward` (call with the discriminator)."""

    _target_: str = "peg_torchrl.objectives.DiscriminatorReward"
    _partial_: bool = True
    form: str = "airl"
    absorbing: bool = False
    gamma: float = 0.99


@dataclass
class GAILLossConfig:
    """:class:`peg_torchrl.objectives.GAIL` (call with actor, critic, discriminator)."""

    _target_: str = "peg_torchrl.objectives.GAIL"
    _partial_: bool = True
    gamma: float = 0.99
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coeff: float = 0.01
    critic_coeff: float = 1.0
    loss_critic_type: str = "smooth_l1"
    normalize_advantage: bool = True
    reward_form: str = "airl"
    absorbing: bool = False
    gradient_penalty: float = 0.0
    label_smoothing: float = 0.0
    discriminator_batch_size: Optional[int] = None


@dataclass
class BCLossConfig:
    """:class:`peg_torchrl.objectives.DiscreteBCLoss` (call with the actor)."""

    _target_: str = "peg_torchrl.objectives.DiscreteBCLoss"
    _partial_: bool = True
    label_smoothing: float = 0.0


# --- demonstrations (peg_torchrl.data, peg-collect) -----------------------------------


@dataclass
class CommandMappingConfig:
    """Teleop device axes -> wrench: :class:`peg_torchrl.data.teleop.CommandMapping` (N, N·m)."""

    _target_: str = "peg_torchrl.data.teleop.CommandMapping"
    down_force_n: float = 10.0
    lift_force_n: float = 13.0
    lateral_force_n: float = 5.0
    tilt_torque_nm: float = 0.05
    yaw_torque_nm: float = 0.0
    deadzone: float = 0.05


@dataclass
class LabellerConfig:
    """Wrench command -> one of the 4 actions: :class:`peg_torchrl.data.WrenchLabeller`."""

    _target_: str = "peg_torchrl.data.WrenchLabeller"
    push_threshold_n: float = 2.0
    wiggle_force_threshold_n: float = 0.5
    wiggle_torque_threshold_nm: float = 0.005
    hold_s: float = 0.1


@dataclass
class ScriptedDemosConfig:
    """``demos=scripted``: headless :class:`~peg_torchrl.envs.ScriptedExpert` episodes;
    ``expert.epsilon`` is the action noise (probability of a random action per step)."""

    source: str = "scripted"
    path: str = "data/demos/scripted"
    expert: ExpertConfig = field(default_factory=lambda: ExpertConfig(epsilon=0.05))
    only_success: bool = True
    max_attempts: Optional[int] = None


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


@dataclass
class KeyBindingsConfig:
    """Control -> key (a GLFW key name such as ``LEFT``, ``F12``, ``KP_4``, or one
    character); ``null`` unbinds. Mirrors ``peg_torchrl.data.devices.DEFAULT_BINDINGS``."""

    x_minus: Optional[str] = "LEFT"
    x_plus: Optional[str] = "RIGHT"
    y_minus: Optional[str] = "DOWN"
    y_plus: Optional[str] = "UP"
    z_minus: Optional[str] = None
    z_plus: Optional[str] = None
    roll_minus: Optional[str] = "DELETE"
    roll_plus: Optional[str] = "INSERT"
    pitch_minus: Optional[str] = "END"
    pitch_plus: Optional[str] = "HOME"
    yaw_minus: Optional[str] = None
    yaw_plus: Optional[str] = None
    lift: Optional[str] = "7"
    centre: Optional[str] = "6"
    start: Optional[str] = "ENTER"
    save: Optional[str] = "ENTER"
    discard: Optional[str] = "8"
    quit: Optional[str] = "9"


@dataclass
class KeyboardDeviceConfig:
    """``device=keyboard``: :class:`peg_torchrl.data.devices.KeyboardDevice` (``step``: a
    fraction of full scale per press; ``return_time_s``: s, ``null`` keeps axes put)."""

    _target_: str = "peg_torchrl.data.devices.KeyboardDevice"
    step: float = 0.5
    return_time_s: Optional[float] = 0.3
    bindings: KeyBindingsConfig = field(default_factory=KeyBindingsConfig)


@dataclass
class SpaceMouseDeviceConfig:
    """``device=spacemouse``: :class:`peg_torchrl.data.devices.SpaceMouseDevice`."""

    _target_: str = "peg_torchrl.data.devices.SpaceMouseDevice"
    device: Optional[str] = None
    device_index: int = 0
    axis_signs: list[float] = field(default_factory=lambda: [1.0] * 6)
    start_button: int = 0
    discard_button: int = 1


@dataclass
class ReplayDeviceConfig:
    """``device=replay``: replays the commands of episode ``episode`` of dataset ``path``
    (converted to axes with ``demos.mapping``)."""

    _target_: str = "peg_torchrl.data.devices.ReplayDevice.from_dataset"
    path: str = "???"
    episode: int = 0


@dataclass
class CollectConfig:
    """``peg-collect``: record demonstrations (``n_episodes=0`` records none), then
    optionally plot one (``plot=true``, episode ``plot_episode``)."""

    env: Any = None
    demos: Any = None
    device: Any = None
    n_episodes: int = 8
    seed: int = 0
    plot: bool = False
    plot_episode: int = -1
    output: str = "collect.json"


def register() -> None:
    cs = ConfigStore.instance()
    cs.store(name="eval_schema", node=EvalConfig)
    cs.store(group="env", name="sim_schema", node=SimEnvConfig)
    cs.store(group="model", name="conv_schema", node=ConvModelConfig)
    cs.store(group="model", name="mlp_schema", node=MLPModelConfig)
    cs.store(group="discriminator", name="mlp_schema", node=DiscriminatorConfig)
    cs.store(name="collect_schema", node=CollectConfig)
    cs.store(group="demos", name="scripted_schema", node=ScriptedDemosConfig)
    cs.store(group="demos", name="teleop_schema", node=TeleopDemosConfig)
    cs.store(group="device", name="keyboard_schema", node=KeyboardDeviceConfig)
    cs.store(group="device", name="spacemouse_schema", node=SpaceMouseDeviceConfig)
    cs.store(group="device", name="replay_schema", node=ReplayDeviceConfig)
