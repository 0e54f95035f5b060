"""Hydra schemas of ``peg-train`` (``conf/config.yaml``): the algorithms
(``algo=gail|bc|ppo``), loggers, held-out evaluation and checkpoints. The losses' schemas
are generated from their signatures beside them (:mod:`peg_torchrl.objectives`); the
ranges here are declared on the fields (:mod:`peg_torchrl.bounds`) and checked by
:func:`~peg_torchrl.trainers.common.validate_config` before anything is built."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from peg_torchrl.bounds import SEED, bounded
from peg_torchrl.objectives.bc import BCLossConfig
from peg_torchrl.objectives.gail import GAILLossConfig
from peg_torchrl.objectives.ppo import PPOLossConfig

ALGOS = ("gail", "bc", "ppo")
LOGGERS = ("csv", "tensorboard", "wandb")


LR = dict(gt=0, note="a learning rate")


@dataclass
class PPOAlgoConfig:
    """``algo=ppo``: PPO on the task reward, the RL baseline (Inoue et al. needed >= 100
    episodes). An iteration rolls out ``episodes_per_iter`` episodes (one batched env, or
    ``parallel`` worker processes), then runs ``ppo_epochs`` epochs of minibatches;
    ``anneal_lr`` decays the policy/critic learning rate linearly from ``lr`` to 0 over
    the iterations."""

    name: str = bounded("ppo", choices=ALGOS)
    episodes: int = bounded(100, ge=1, integer=True, unit="training episodes")
    episodes_per_iter: int = bounded(1, ge=1, integer=True)
    parallel: bool = False
    ppo_epochs: int = bounded(10, ge=1, integer=True)
    minibatch_size: int = bounded(256, ge=1, integer=True)
    lr: float = bounded(3e-4, **LR)
    anneal_lr: bool = False
    max_grad_norm: float = bounded(0.5, gt=0)
    loss: PPOLossConfig = field(default_factory=PPOLossConfig)


@dataclass
class GAILAlgoConfig(PPOAlgoConfig):
    """``algo=gail``: the paper's schedule per iteration: roll out, train the discriminator
    ``discriminator_iters`` (K) times on balanced random expert/policy batches, relabel the
    rewards, GAE, ``ppo_epochs`` generator epochs (20, not PPO's 10: one episode is all the
    generator gets per iteration; docs/training.md). ``anneal_lr`` (on) decays the
    generator's learning rate, not the discriminator's ``discriminator_lr``.
    ``policy_buffer`` keeps that many recent policy transitions for the discriminator (0:
    the current rollout only, as the paper); ``bc_warm_start_epochs`` BC epochs on the demos
    before the first episode."""

    name: str = bounded("gail", choices=ALGOS)
    episodes: int = bounded(20, ge=1, integer=True, unit="training episodes")
    discriminator_iters: int = bounded(100, ge=1, integer=True, note="K; the paper: 100-500")
    ppo_epochs: int = bounded(20, ge=1, integer=True)
    anneal_lr: bool = True
    discriminator_lr: float = bounded(1e-3, **LR)
    policy_buffer: int = bounded(0, ge=0, integer=True, unit="transitions")
    bc_warm_start_epochs: int = bounded(0, ge=0, integer=True)
    bc_lr: float = bounded(1e-3, **LR)
    bc_batch_size: int = bounded(256, ge=1, integer=True)
    loss: GAILLossConfig = field(default_factory=GAILLossConfig)


@dataclass
class BCAlgoConfig:
    """``algo=bc``: cross-entropy on the labelled demos, ``epochs`` at most, validation on
    ``val_fraction`` of the episodes, early stop after ``patience`` epochs without a better
    validation loss (the best weights are kept)."""

    name: str = bounded("bc", choices=ALGOS)
    epochs: int = bounded(200, ge=1, integer=True)
    batch_size: int = bounded(256, ge=1, integer=True)
    lr: float = bounded(1e-3, **LR)
    weight_decay: float = bounded(0.0, ge=0)
    val_fraction: float = bounded(0.25, ge=0, lt=1)
    patience: int = bounded(10, ge=1, integer=True, unit="epochs")
    loss: BCLossConfig = field(default_factory=BCLossConfig)


@dataclass
class CSVLoggerConfig:
    """``logger=csv``: ``torchrl.record.loggers.CSVLogger`` into ``<run>/logs``."""

    backend: str = bounded("csv", choices=LOGGERS)


@dataclass
class TensorboardLoggerConfig:
    """``logger=tensorboard``: ``TensorboardLogger`` into ``<run>/logs`` (needs tensorboard)."""

    backend: str = bounded("tensorboard", choices=LOGGERS)


@dataclass
class WandbLoggerConfig:
    """``logger=wandb``: ``WandbLogger`` (needs wandb); ``offline`` unless told otherwise."""

    backend: str = bounded("wandb", choices=LOGGERS)
    project: str = "peg-torchrl"
    offline: bool = True


@dataclass
class TrainEvalConfig:
    """Evaluation of the policy on held-out starts: ``episodes`` starts seeded
    ``seed + j`` (fixed across runs), every ``every`` training episodes (0: only at the
    end); ``deterministic`` takes the most likely action instead of sampling. ``batch``:
    simulations stepped together (simulated env only; 1 runs one episode at a time): the
    same starts either way, other action samples, and several times faster."""

    episodes: int = bounded(20, ge=0, integer=True, note="0: no evaluation")
    every: int = bounded(0, ge=0, integer=True, unit="episodes", note="0: only at the end")
    deterministic: bool = False
    seed: int = bounded(1_000_000, **SEED)
    batch: int = bounded(20, ge=1, integer=True, unit="simulations", note="1: one episode at a time")


@dataclass
class CheckpointConfig:
    """A checkpoint every ``every`` iterations (0: only the last), the ``keep`` newest kept."""

    every: int = bounded(1, ge=0, integer=True, unit="iterations")
    keep: int = bounded(3, ge=1, integer=True, unit="checkpoints")


@dataclass
class TrainConfig:
    """``peg-train``: GAIL (default), BC or PPO on the task; see docs/training.md."""

    env: Any = None
    algo: Any = None
    model: Any = None
    discriminator: Any = None
    demos: Any = None
    logger: Any = None
    seed: int = bounded(0, **SEED)
    n_demos: int = bounded(8, ge=1, integer=True, unit="demonstrations")
    resume: Optional[str] = None
    #: resume across a change of MuJoCo, torch, numpy, torchrl, tensordict or Python (warns)
    resume_force: bool = False
    threads: int = bounded(1, ge=1, integer=True)
    progress: bool = True
    plots: bool = True
    eval: TrainEvalConfig = field(default_factory=TrainEvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    #: A dotted key of the run's result (``eval.success_rate``) that ``peg-train`` returns
    #: as a float, for sweepers that optimise it (``hydra/sweeper=optuna_gail``).
    objective: Optional[str] = None


#: ``algo=<name>`` -> its schema; ``logger=<backend>`` -> its schema.
ALGO_SCHEMAS = {"gail": GAILAlgoConfig, "bc": BCAlgoConfig, "ppo": PPOAlgoConfig}
LOGGER_SCHEMAS = {"csv": CSVLoggerConfig, "tensorboard": TensorboardLoggerConfig, "wandb": WandbLoggerConfig}
