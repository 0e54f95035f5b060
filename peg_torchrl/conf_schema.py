"""The Hydra ConfigStore: every schema registered under the name the YAML files in
``conf/`` extend (``defaults: [/_schemas/<group>/<choice>@_here_]``; a primary config,
``defaults: [<name>_schema]``). The schemas themselves sit beside the
classes they build (or are generated from their signatures): envs, modules, objectives,
collection, evaluation and trainers each own theirs."""

from __future__ import annotations

from hydra.core.config_store import ConfigStore

from peg_torchrl import objectives
from peg_torchrl.collection import configs as collection
from peg_torchrl.cores import available_cores
from peg_torchrl.envs.cell import RobotModelConfig
from peg_torchrl.envs.hardware import HardwareEnvConfig
from peg_torchrl.envs.torchrl_env import SimEnvConfig
from peg_torchrl.evaluation.configs import EvalConfig
from peg_torchrl.modules.configs import ConvModelConfig, DiscriminatorConfig, MLPModelConfig
from peg_torchrl.trainers.configs import ALGO_SCHEMAS, LOGGER_SCHEMAS, TrainConfig

#: (group, choice) -> schema: ``conf/<group>/<choice>.yaml`` extends ``_schemas/<group>/<choice>``
#: (no group: a primary config, ``conf/<name>.yaml``).
SCHEMAS = {
    (None, "eval"): EvalConfig,
    (None, "collect"): collection.CollectConfig,
    (None, "train"): TrainConfig,
    ("env", "sim"): SimEnvConfig,
    ("env", "hardware"): HardwareEnvConfig,
    # conf/env/robot/<preset>.yaml: ROBOT_PRESETS' values (peg_torchrl.envs.cell; a test keeps them equal)
    ("env/robot", "model"): RobotModelConfig,
    ("model", "conv"): ConvModelConfig,
    ("model", "mlp"): MLPModelConfig,
    ("discriminator", "mlp"): DiscriminatorConfig,
    ("demos", "scripted"): collection.ScriptedDemosConfig,
    ("demos", "teleop"): collection.TeleopDemosConfig,
    ("device", "keyboard"): collection.KeyboardDeviceConfig,
    ("device", "spacemouse"): collection.SpaceMouseDeviceConfig,
    ("device", "replay"): collection.ReplayDeviceConfig,
    **{("algo", name): node for name, node in ALGO_SCHEMAS.items()},
    **{("logger", name): node for name, node in LOGGER_SCHEMAS.items()},
    # the losses alone, for another project's config: defaults: [gail_loss_schema]
    (None, "gail_loss"): objectives.GAILLossConfig,
    (None, "ppo_loss"): objectives.PPOLossConfig,
    (None, "bc_loss"): objectives.BCLossConfig,
    (None, "discriminator_loss"): objectives.DiscriminatorLossConfig,
    (None, "discriminator_reward"): objectives.DiscriminatorRewardConfig,
}




def register() -> None:
    """Store every schema of :data:`SCHEMAS` in Hydra's ConfigStore (``_schemas/<group>/<choice>``,
    kept out of the group's own choices; a primary config's as ``<name>_schema``),
    and register the ``${available_cores:}`` resolver (the local launcher's job count)."""
    from omegaconf import OmegaConf

    OmegaConf.register_new_resolver("available_cores", available_cores, replace=True)
    cs = ConfigStore.instance()
    for (group, name), node in SCHEMAS.items():
        if group is None:  # a primary config's schema: <name>_schema
            cs.store(name=f"{name}_schema", node=node)
        else:  # a group choice's: _schemas/<group>/<choice>, out of the choices
            cs.store(group=f"_schemas/{group}", name=name, node=node)
