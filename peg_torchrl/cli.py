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


DEMO_SOURCES = ("scripted", "teleop")


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(path)


@hydra.main(version_base="1.3", config_path="pkg://peg_torchrl.conf", config_name="collect")
def collect_main(cfg: DictConfig) -> dict:
    """``peg-collect``: :func:`collect` into the Hydra run directory."""
    return collect(cfg, Path(HydraConfig.get().runtime.output_dir))


def collect(cfg: DictConfig, run_dir: Path) -> dict:
    """Record demonstrations (``demos=scripted|teleop``) into ``demos.path``; optionally
    plot one episode like the paper's Fig. 6 (``plot=true``); write ``cfg.output`` (JSON)
    and the plot into ``run_dir``. Returns the summary."""
    from hydra.utils import to_absolute_path

    from peg_torchrl.data import read_demos, record_scripted
    from peg_torchrl.data.plot import plot_episode

    source = cfg.demos.source
    if source not in DEMO_SOURCES:
        raise ValueError(f"demos.source={source!r} is invalid: expected one of {DEMO_SOURCES}")
    path = Path(to_absolute_path(cfg.demos.path))
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    task = OmegaConf.to_container(cfg.env.task, resolve=True)
    env_kwargs = dict(clearance_um=cfg.env.clearance_um, task=task)
    hardware = "host" in cfg.env  # env=hardware: the robot (or peg-robot-emulator) behind the UDP link
    if hardware and source == "scripted" and cfg.n_episodes > 0:
        raise ValueError("demos=scripted records the simulated expert: with env=hardware use demos=teleop, "
                         "or record scripted demos with env=sim")
    results = []
    if cfg.n_episodes > 0 and source == "scripted":
        expert = OmegaConf.to_container(cfg.demos.expert, resolve=True)
        expert.pop("_target_", None)
        results = record_scripted(path, cfg.n_episodes, seed=cfg.seed, epsilon=expert.pop("epsilon"),
                                  expert=expert, only_success=cfg.demos.only_success,
                                  max_attempts=cfg.demos.max_attempts, **env_kwargs)
    elif cfg.n_episodes > 0:
        from peg_torchrl.data.teleop import run_teleop

        mapping = instantiate(cfg.demos.mapping)
        labeller = instantiate(cfg.demos.labeller,
                               control_timestep_s=cfg.env.task.episode.control_timestep_s)
        extra = {"mapping": mapping} if cfg.device._target_.endswith("ReplayDevice.from_dataset") else {}
        if extra:
            OmegaConf.update(cfg, "device.path", to_absolute_path(cfg.device.path))
        device = instantiate(cfg.device, **extra)
        if hardware:  # the teleop wrench goes through the hardware env (safety filter, link)
            env_kwargs = dict(env=instantiate(cfg.env, seed=cfg.seed, transforms=False, mode="wrench"))
        results = run_teleop(path, device, cfg.n_episodes, seed=cfg.seed, mapping=mapping, labeller=labeller,
                             save_failures=cfg.demos.save_failures, realtime=cfg.demos.realtime,
                             viewer=cfg.demos.viewer, max_ticks=cfg.demos.max_ticks, **env_kwargs)
        if hardware:
            env_kwargs["env"].close()
    demos = read_demos(path)
    saved = [r for r in results if r.saved_as is not None]
    summary = {
        "dataset": str(path),
        "source": demos.meta["source"],
        "clearance_um": demos.meta["clearance_um"],
        "episodes_in_dataset": demos.n_episodes,
        "steps_in_dataset": demos.meta["n_steps"],
        "attempts": [r.__dict__ for r in results],
        "saved": len(saved),
    }
    if cfg.plot:
        index = cfg.plot_episode % demos.n_episodes
        summary["plot"] = str(plot_episode(demos, index, out=run_dir / f"episode_{index}.png"))
    _write_json(run_dir / cfg.output, {"config": OmegaConf.to_container(cfg, resolve=True), **summary})
    times = [r.duration_s for r in saved]
    mean = f", mean insertion time {sum(times) / len(times):.2f} s" if times else ""
    print(f"{source}: saved {len(saved)} of {len(results)} attempts{mean}; {path} holds "
          f"{demos.n_episodes} episodes ({demos.meta['n_steps']} steps)")
    if cfg.plot:
        print(f"plot: {summary['plot']}")
    print(f"saved {run_dir / cfg.output}")
    return summary


@hydra.main(version_base="1.3", config_path="pkg://peg_torchrl.conf", config_name="config")
def train_main(cfg: DictConfig) -> dict:
    """Train GAIL (default), BC or PPO (``algo=...``); ``resume=RUN_DIR`` continues a run.
    Prints the trained policy's success rate and insertion time on held-out starts."""
    from hydra.utils import get_original_cwd

    from peg_torchrl.trainers import train

    hydra_cfg = HydraConfig.get()
    return train(cfg, hydra_cfg.runtime.output_dir, user_overrides=list(hydra_cfg.overrides.task),
                 base_dir=Path(get_original_cwd()))
