"""The Hydra ConfigStore: every schema registered under the name the YAML files in
``conf/`` extend (``defaults: [<name>_schema]``). The schemas themselves sit beside the
classes they build (or are generated from their signatures): envs, modules, objectives,
collection, evaluation and trainers each own theirs."""

from __future__ import annotations

from hydra.core.config_store import ConfigStore

from peg_torchrl.collection.configs import (
    CollectConfig,
    KeyboardDeviceConfig,
    ReplayDeviceConfig,
    ScriptedDemosConfig,
    SpaceMouseDeviceConfig,
    TeleopDemosConfig,
)
from peg_torchrl.envs.hardware import HardwareEnvConfig
from peg_torchrl.envs.torchrl_env import SimEnvConfig
from peg_torchrl.evaluation.configs import EvalConfig
from peg_torchrl.modules.configs import ConvModelConfig, DiscriminatorConfig, MLPModelConfig
from peg_torchrl.objectives import (
    BCLossConfig,
    DiscriminatorLossConfig,
    DiscriminatorRewardConfig,
    GAILLossConfig,
    PPOLossConfig,
)
from peg_torchrl.trainers.configs import (
    BCAlgoConfig,
    CSVLoggerConfig,
    GAILAlgoConfig,
    PPOAlgoConfig,
    TensorboardLoggerConfig,
    TrainConfig,
    WandbLoggerConfig,
)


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
    # the losses alone, for a config of another project: defaults: [gail_loss_schema]
    for name, node in (("gail_loss", GAILLossConfig), ("ppo_loss", PPOLossConfig), ("bc_loss", BCLossConfig),
                       ("discriminator_loss", DiscriminatorLossConfig),
                       ("discriminator_reward", DiscriminatorRewardConfig)):
        cs.store(name=f"{name}_schema", node=node)
