"""What PPO sees in a jam: per action, the discriminator reward and the GAE advantage of
the steps a trained GAIL run spends stuck, for several GAE lambdas.

The run's last checkpoint gives the policy, the critic and the discriminator. One episode
of that policy (sampled actions) runs from the start of env seed ``--start``; its
discriminator rewards are computed as in training (``algo.loss.reward_form``), then GAE
with each ``--lambdas`` value. A step is *stuck* when the tip is in the hole and moved less
than 20 µm over the preceding second (the jam rule of ``peg-eval``). If the actions' mean
advantages are not ordered like their mean rewards, the advantage noise of the later
sampled actions hides the discriminator's preference from PPO; the last column is the
gap between the mean advantages of the wiggling and the other actions in units of the
advantages' standard deviation (the signal PPO has per sample).

    python benchmarks/gail_advantage.py outputs/train/<run> --start 15 --lambdas 0.95 0.8 0.5 0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from torchrl.objectives.value import GAE

from peg_torchrl.artifacts.checkpoint import load_checkpoint
from peg_torchrl.envs.actions import ACTION_WIGGLES, PegAction
from peg_torchrl.evaluation.metrics import JAM_PROGRESS_MM, JAM_WINDOW_S
from peg_torchrl.trainers.common import (
    build_env,
    build_networks,
    flatten_valid,
    rollout_episodes,
    task_config,
)


def stuck_mask(depth_mm: np.ndarray, window: int) -> np.ndarray:
    """Steps in the hole whose depth grew by less than the jam threshold over ``window``."""
    before = np.concatenate([np.full(window, depth_mm[0]), depth_mm[:-window]])
    return (depth_mm > 0.0) & (depth_mm - before < JAM_PROGRESS_MM) & (np.arange(len(depth_mm)) >= window)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a peg-train GAIL run dir (or checkpoint file)")
    parser.add_argument("--start", type=int, default=15, help="env seed of the episode's start")
    parser.add_argument("--lambdas", type=float, nargs="+", default=[0.95, 0.8, 0.5, 0.0])
    parser.add_argument("--seed", type=int, default=0, help="torch seed of the sampled actions")
    args = parser.parse_args()
    torch.set_num_threads(1)

    payload = load_checkpoint(args.run)
    cfg = OmegaConf.create(payload["config"])
    if cfg.algo.name != "gail":
        raise SystemExit(f"{payload['path']}: algo={cfg.algo.name!r}, expected a GAIL run")
    env = build_env(cfg, seed=args.start, num_envs=1)
    control_timestep_s = task_config(env).episode.control_timestep_s
    nets = build_networks(cfg, env)
    state = payload["state"]["algo"]
    for name in ("actor", "critic", "discriminator"):
        nets[name].load_state_dict(state[name])
    from hydra.utils import instantiate

    gail = instantiate(cfg.algo.loss)(nets["actor"], nets["critic"], nets["discriminator"])
    torch.manual_seed(args.seed)
    rollout = gail.reward(rollout_episodes(env, nets["actor"], args.start))
    env.close()
    steps = flatten_valid(rollout)
    depth = steps["depth"].reshape(-1).numpy()
    stuck = stuck_mask(depth, int(round(JAM_WINDOW_S / control_timestep_s)))
    action = steps["action"].argmax(-1).numpy()
    reward = steps["next", "reward"].reshape(-1).numpy()
    success = bool(steps["next", "terminated"][-1])
    print(f"{payload['path']} (iteration {payload['iteration']}, GAE lambda trained with "
          f"{cfg.algo.loss.lmbda}), start {args.start}: {len(depth)} steps, "
          f"{'success' if success else 'failed'}, {int(stuck.sum())} stuck")
    if not stuck.any():
        raise SystemExit("no stuck step in this episode: try another --start")
    masks = [stuck & (action == a) for a in range(len(PegAction))]
    names = [PegAction(a).name.lower() for a in range(len(PegAction))]
    header = "lambda | " + " | ".join(f"{n} (n={int(m.sum())})" for n, m in zip(names, masks))
    print("mean discriminator reward of the stuck steps per action:")
    print("       | " + " | ".join(f"{reward[m].mean():+.2f}" if m.any() else "-" for m in masks))
    print("mean advantage ± std of the stuck steps per action:")
    print(header + " | (wiggling - not wiggling) / std")
    for lmbda in args.lambdas:
        gae = GAE(gamma=cfg.algo.loss.gamma, lmbda=lmbda, value_network=nets["critic"])
        with torch.no_grad():
            adv = flatten_valid(gae(rollout.clone()))["advantage"].reshape(-1).numpy()
        cells = [f"{adv[m].mean():+.2f} ± {adv[m].std():.2f}" if m.any() else "-" for m in masks]
        order = np.argsort([-adv[m].mean() if m.any() else np.inf for m in masks])
        wiggles = stuck & ACTION_WIGGLES[action]
        gap = (adv[wiggles].mean() - adv[stuck & ~wiggles].mean()) / adv[stuck].std()
        print(f"{lmbda:6.2f} | " + " | ".join(cells) + f" | {gap:+.2f}   best first: "
              + ", ".join(names[a] for a in order))


if __name__ == "__main__":
    main()
