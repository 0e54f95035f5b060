"""Command-line entry points (Hydra apps)."""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import RandomPolicy

from peg_torchrl.conf_schema import register

register()

POLICIES = ("scripted", "push", "random")


class ConstantActionPolicy(TensorDictModuleBase):
    """Always the same discrete action (``PegAction.PUSH``: the plain-push baseline)."""

    def __init__(self, action_spec, action: int):
        super().__init__()
        self.in_keys, self.out_keys = [], ["action"]
        self.spec, self.action = action_spec, int(action)

    def forward(self, tensordict):
        value = torch.zeros(self.spec.shape, dtype=self.spec.dtype)
        value[..., self.action] = 1
        return tensordict.set("action", value)


def make_policy(name: str, env, expert_cfg: DictConfig | None = None, seed: int = 0):
    """A TensorDict policy by name: the scripted expert, plain push, or uniform random."""
    from peg_torchrl.envs import ScriptedExpert
    from peg_torchrl.envs.actions import PegAction

    if name == "scripted":
        if expert_cfg is None:
            return ScriptedExpert(seed=seed).as_module()
        return instantiate(expert_cfg, seed=seed).as_module()
    if name == "push":
        return ConstantActionPolicy(env.action_spec, PegAction.PUSH)
    if name == "random":
        torch.manual_seed(seed)
        return RandomPolicy(env.action_spec)
    raise ValueError(f"policy={name!r} is invalid: expected one of {POLICIES}")


@hydra.main(version_base="1.3", config_path="pkg://peg_torchrl.conf", config_name="eval")
def eval_main(cfg: DictConfig) -> dict:
    """Run a policy on the task; print and save success rate and insertion time."""
    from tqdm import tqdm

    from peg_torchrl.evaluation import run_episodes, summarize

    if cfg.policy not in POLICIES:
        raise ValueError(f"policy={cfg.policy!r} is invalid: expected one of {POLICIES}")
    env = instantiate(cfg.env, seed=cfg.seed)
    policy = make_policy(cfg.policy, env, cfg.expert, cfg.seed)
    dt = env.base_env.config.episode.control_timestep_s
    bar = tqdm(total=cfg.n_episodes, desc=f"peg-eval {cfg.policy}", disable=None)

    def progress(result):
        bar.update(1)
        bar.set_postfix(success=result.success, time_s=f"{result.duration_s:.2f}")

    results = run_episodes(env, policy, cfg.n_episodes, dt, progress)
    bar.close()
    summary = summarize(results)
    out = Path(HydraConfig.get().runtime.output_dir) / cfg.output
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps({"config": OmegaConf.to_container(cfg, resolve=True),
                               **summary.to_dict()}, indent=2))
    tmp.replace(out)
    print(f"{cfg.policy} policy, {cfg.n_episodes} episodes: {summary.line()}")
    print(f"saved {out}")
    return summary.to_dict()
