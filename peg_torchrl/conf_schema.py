"""Hydra structured-config schemas, registered in the ConfigStore.

One dataclass per config group choice (``env=sim`` ...), so that a typo or a wrong type in
an override fails at composition with Hydra's own message. The YAML files in ``conf/``
extend these schemas (``defaults: [<name>_schema]``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore

from peg_torchrl.envs.config import SimTaskConfig, TaskConfig
from peg_torchrl.envs.transforms import DEFAULT_EPS, DEFAULT_HISTORY, DEFAULT_WINDOW
from peg_torchrl.robot.config import LinkConfig, SafetyConfig


@dataclass
class SimEnvConfig:
    """``env=sim``: arguments of :func:`peg_torchrl.envs.make_env`."""

    _target_: str = "peg_torchrl.envs.make_env"
    clearance_um: Optional[float] = None
    task: SimTaskConfig = field(default_factory=SimTaskConfig)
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
class VideoConfig:
    """``peg-eval video=true`` records ``video_opts.episodes`` episodes rendered offscreen
    (``MUJOCO_GL=egl``) into ``<run>/<name>.mp4`` (a GIF without an encoder:
    ``format=auto|mp4|gif``) at ``fps`` frames per second of simulated time, ``width`` x
    ``height`` pixels plus a side panel (``panel``) with the action and the wrench."""

    episodes: int = 2
    fps: float = 25.0
    width: int = 480
    height: int = 360
    format: str = "auto"
    panel: bool = True
    name: str = "video"


@dataclass
class EvalConfig:
    """``peg-eval``: run a policy (``policy=scripted|push|random`` or ``checkpoint=PATH``:
    an exported policy, a run dir or a checkpoint) for ``n_episodes`` and report success,
    insertion time, jams, forces and penetration; ``plots`` writes Fig. 7 (``traces``
    episodes), Fig. 8 (of the checkpoint's run) and, with ``compare_untrained``, Fig. 9;
    ``video`` records episodes; ``sweep=DIR`` aggregates a multirun dir instead."""

    env: Any = None
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    policy: Optional[str] = None
    checkpoint: Optional[str] = None
    deterministic: bool = False
    compare_untrained: bool = False
    n_episodes: int = 20
    seed: int = 0
    threads: int = 1
    progress: bool = True
    plots: bool = True
    traces: int = 5
    video: bool = False
    video_opts: VideoConfig = field(default_factory=VideoConfig)
    sweep: Optional[str] = None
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
    #: GAE lambda. 0.5, not PPO's usual 0.95: the discriminator reward is dense and differs
    #: between actions by a few nats, and at 100 Hz a 0.95 lambda sums the reward noise of
    #: ~20 later sampled actions into each advantage, which buries that difference
    #: (docs/results.md, "GAE lambda").
    lmbda: float = 0.5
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

    _target_: str = "peg_torchrl.collection.teleop.CommandMapping"
    down_force_n: float = 10.0
    lift_force_n: float = 13.0
    lateral_force_n: float = 5.0
    tilt_torque_nm: float = 0.05
    yaw_torque_nm: float = 0.0
    deadzone: float = 0.05


@dataclass
class LabellerConfig:
    """Wrench command -> one of the 4 actions: :class:`peg_torchrl.data.WrenchLabeller`."""

    _target_: str = "peg_torchrl.collection.WrenchLabeller"
    push_threshold_n: float = 2.0
    wiggle_force_threshold_n: float = 0.5
    wiggle_torque_threshold_nm: float = 0.005
    hold_s: float = 0.1


@dataclass
class ScriptedDemosConfig:
    """``demos=scripted``: headless :class:`~peg_torchrl.envs.ScriptedExpert` episodes;
    ``expert.epsilon`` is the action noise (probability of a random action per step);
    ``label`` the stored action: ``executed`` (what the env ran) or ``intended`` (the
    expert's choice before the noise, as in DART)."""

    source: str = "scripted"
    path: str = "data/demos/scripted"
    expert: ExpertConfig = field(default_factory=lambda: ExpertConfig(epsilon=0.05))
    label: str = "executed"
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

    _target_: str = "peg_torchrl.collection.devices.KeyboardDevice"
    step: float = 0.5
    return_time_s: Optional[float] = 0.3
    bindings: KeyBindingsConfig = field(default_factory=KeyBindingsConfig)


@dataclass
class SpaceMouseDeviceConfig:
    """``device=spacemouse``: :class:`peg_torchrl.data.devices.SpaceMouseDevice`."""

    _target_: str = "peg_torchrl.collection.devices.SpaceMouseDevice"
    device: Optional[str] = None
    device_index: int = 0
    axis_signs: list[float] = field(default_factory=lambda: [1.0] * 6)
    start_button: int = 0
    discard_button: int = 1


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
    n_episodes: int = 8
    seed: int = 0
    plot: bool = False
    plot_episode: int = -1
    output: str = "collect.json"


# --- training (peg-train, peg_torchrl.trainers) ----------------------------------------


@dataclass
class HardwareEnvConfig:
    """``env=hardware``: the robot behind the YRC1000 UDP link, or ``peg-robot-emulator``
    (:func:`peg_torchrl.envs.hardware.make_hardware_env`; docs/hardware.md). ``host``/``port``:
    the controller (loopback by default: the emulator); ``task``: the task contract
    (geometry, actions, start distribution, episode rules and control period, as
    ``env=sim`` without its simulator groups ``contact`` and ``controller``); ``link``:
    :class:`~peg_torchrl.robot.config.LinkConfig`; ``safety``:
    :class:`~peg_torchrl.robot.config.SafetyConfig`. One robot: ``num_envs`` is
    ``null`` or 1."""

    _target_: str = "peg_torchrl.envs.hardware.make_hardware_env"
    host: str = "127.0.0.1"
    port: int = 10040
    clearance_um: Optional[float] = 6.0
    task: TaskConfig = field(default_factory=TaskConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    num_envs: Optional[int] = None
    window: int = DEFAULT_WINDOW
    eps: float = DEFAULT_EPS
    history: int = DEFAULT_HISTORY
    obs_keys: list[str] = field(default_factory=lambda: ["pose", "wrench"])


@dataclass
class PPOLossConfig:
    """TorchRL ``ClipPPOLoss`` and ``GAE`` on the task reward (``algo=ppo``)."""

    gamma: float = 0.99
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coeff: float = 0.01
    critic_coeff: float = 1.0
    loss_critic_type: str = "smooth_l1"
    normalize_advantage: bool = True


@dataclass
class PPOAlgoConfig:
    """``algo=ppo``: PPO on the task reward, the RL baseline (Inoue et al. needed >= 100
    episodes). An iteration rolls out ``episodes_per_iter`` episodes (one batched env, or
    ``parallel`` worker processes), then runs ``ppo_epochs`` epochs of minibatches."""

    name: str = "ppo"
    episodes: int = 100
    episodes_per_iter: int = 1
    parallel: bool = False
    ppo_epochs: int = 10
    minibatch_size: int = 256
    lr: float = 3e-4
    #: decay the policy/critic learning rate linearly from ``lr`` to 0 over the iterations
    anneal_lr: bool = False
    max_grad_norm: float = 0.5
    loss: PPOLossConfig = field(default_factory=PPOLossConfig)


@dataclass
class GAILAlgoConfig:
    """``algo=gail``: the paper's schedule per iteration: roll out, train the discriminator
    ``discriminator_iters`` (K) times on balanced random expert/policy batches, relabel the
    rewards, GAE, ``ppo_epochs`` generator epochs. ``policy_buffer`` keeps that many recent
    policy transitions for the discriminator (0: the current rollout only, as the paper);
    ``bc_warm_start_epochs`` BC epochs on the demos before the first episode."""

    name: str = "gail"
    episodes: int = 20
    episodes_per_iter: int = 1
    parallel: bool = False
    discriminator_iters: int = 100
    #: 20, not PPO's 10: one episode (~1000-2000 steps) per iteration is all the generator
    #: gets, and twice the passes over it took held-out success after 10 episodes from 89 %
    #: to 96 % over 5 seeds (30: 80 % on the one seed tried; docs/results.md, "PPO epochs").
    ppo_epochs: int = 20
    minibatch_size: int = 256
    lr: float = 3e-4
    #: decay the generator's (policy + critic) learning rate linearly from ``lr`` to 0 over
    #: the iterations; the discriminator's stays ``discriminator_lr``. On by default: with a
    #: constant lr the policy kept drifting after it was good (mean insertion time 11.3 s at
    #: episode 14, 12.7 s at 20; annealed: 11.8 s at 20, 5 seeds; docs/results.md)
    anneal_lr: bool = True
    discriminator_lr: float = 1e-3
    max_grad_norm: float = 0.5
    policy_buffer: int = 0
    bc_warm_start_epochs: int = 0
    bc_lr: float = 1e-3
    bc_batch_size: int = 256
    loss: GAILLossConfig = field(default_factory=lambda: GAILLossConfig(discriminator_batch_size=256))


@dataclass
class BCAlgoConfig:
    """``algo=bc``: cross-entropy on the labelled demos, ``epochs`` at most, validation on
    ``val_fraction`` of the episodes, early stop after ``patience`` epochs without a better
    validation loss (the best weights are kept)."""

    name: str = "bc"
    epochs: int = 200
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.0
    val_fraction: float = 0.25
    patience: int = 10
    loss: BCLossConfig = field(default_factory=BCLossConfig)


@dataclass
class CSVLoggerConfig:
    """``logger=csv``: ``torchrl.record.loggers.CSVLogger`` into ``<run>/logs``."""

    backend: str = "csv"


@dataclass
class TensorboardLoggerConfig:
    """``logger=tensorboard``: ``TensorboardLogger`` into ``<run>/logs`` (needs tensorboard)."""

    backend: str = "tensorboard"


@dataclass
class WandbLoggerConfig:
    """``logger=wandb``: ``WandbLogger`` (needs wandb); ``offline`` unless told otherwise."""

    backend: str = "wandb"
    project: str = "peg-torchrl"
    offline: bool = True


@dataclass
class TrainEvalConfig:
    """Evaluation of the policy on held-out starts: ``episodes`` starts seeded
    ``seed + j`` (fixed across runs), every ``every`` training episodes (0: only at the
    end); ``deterministic`` takes the most likely action instead of sampling. ``batch``:
    simulations stepped together (simulated env only; 1 runs one episode at a time): the
    same starts either way, other action samples, and several times faster."""

    episodes: int = 20
    every: int = 0
    deterministic: bool = False
    seed: int = 1_000_000
    batch: int = 20


@dataclass
class CheckpointConfig:
    """A checkpoint every ``every`` iterations (0: only the last), the ``keep`` newest kept."""

    every: int = 1
    keep: int = 3


@dataclass
class TrainConfig:
    """``peg-train``: GAIL (default), BC or PPO on the task; see docs/training.md."""

    env: Any = None
    algo: Any = None
    model: Any = None
    discriminator: Any = None
    demos: Any = None
    logger: Any = None
    seed: int = 0
    n_demos: int = 8
    resume: Optional[str] = None
    threads: int = 1
    progress: bool = True
    plots: bool = True
    eval: TrainEvalConfig = field(default_factory=TrainEvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    #: A dotted key of the run's result (``eval.success_rate``) that ``peg-train`` returns
    #: as a float, for sweepers that optimise it (``hydra/sweeper=optuna_gail``).
    objective: Optional[str] = None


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
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(group="env", name="hardware_schema", node=HardwareEnvConfig)
    cs.store(group="algo", name="gail_schema", node=GAILAlgoConfig)
    cs.store(group="algo", name="bc_schema", node=BCAlgoConfig)
    cs.store(group="algo", name="ppo_schema", node=PPOAlgoConfig)
    cs.store(group="logger", name="csv_schema", node=CSVLoggerConfig)
    cs.store(group="logger", name="tensorboard_schema", node=TensorboardLoggerConfig)
    cs.store(group="logger", name="wandb_schema", node=WandbLoggerConfig)
