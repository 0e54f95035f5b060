"""``BCTrainer``: behaviour cloning (``algo=bc``): epochs of cross-entropy on the labelled
demos, a validation split by episode, early stopping on the validation loss."""

from __future__ import annotations

import copy
import math

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase

from peg_torchrl.objectives import DiscreteBCLoss


def split_by_episode(steps: TensorDictBase, val_fraction: float) -> tuple[TensorDictBase, TensorDictBase]:
    """``(train, validation)`` steps: the last ``round(val_fraction * n)`` episodes validate
    (at least one when ``val_fraction > 0`` and there are two episodes or more)."""
    episode = steps.get("episode")
    ids = torch.unique(episode)
    n_val = round(val_fraction * len(ids))
    if val_fraction > 0 and len(ids) > 1:
        n_val = min(max(n_val, 1), len(ids) - 1)
    val_ids = ids[len(ids) - n_val:] if n_val else ids[:0]
    is_val = torch.isin(episode, val_ids)
    return steps[~is_val], steps[is_val]


def bc_epoch(loss: DiscreteBCLoss, optim: torch.optim.Optimizer, steps: TensorDictBase,
             batch_size: int) -> dict:
    """One pass over ``steps`` in shuffled minibatches; mean loss and accuracy."""
    n = steps.batch_size[0]
    perm = torch.randperm(n)
    total, acc = 0.0, 0.0
    for start in range(0, n, batch_size):
        out = loss(steps[perm[start:start + batch_size]])
        optim.zero_grad()
        out["loss_bc"].backward()
        optim.step()
        k = min(batch_size, n - start)
        total += float(out["loss_bc"].detach()) * k
        acc += float(out["accuracy"]) * k
    return {"loss_bc": total / n, "accuracy": acc / n}


class BCTrainer:
    """Behaviour cloning; one iteration is one epoch. Stops (``done``) after
    ``patience`` epochs without a lower validation loss and keeps the best weights.

    Args:
        cfg: the ``algo`` config (:class:`~peg_torchrl.conf_schema.BCAlgoConfig`).
        nets: ``actor``.
        demos: the windowed demo transitions ``[N]`` (with ``episode``).
    """

    name = "bc"

    def __init__(self, cfg: DictConfig, nets: dict, demos: TensorDictBase):
        from hydra.utils import instantiate

        self.cfg, self.actor = cfg, nets["actor"]
        self.loss = instantiate(cfg.loss)(self.actor)
        self.optim = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.train_steps, self.val_steps = split_by_episode(demos, cfg.val_fraction)
        self.n_iterations = cfg.epochs
        self.best_loss, self.best_state, self.since_best = math.inf, None, 0
        self.done = False

    @torch.no_grad()
    def validate(self) -> dict:
        if self.val_steps.batch_size[0] == 0:
            return {}
        out = self.loss(self.val_steps)
        return {"val_loss_bc": float(out["loss_bc"]), "val_accuracy": float(out["accuracy"])}

    def iteration(self, iteration: int) -> dict:
        metrics = bc_epoch(self.loss, self.optim, self.train_steps, self.cfg.batch_size)
        metrics.update(self.validate())
        score = metrics.get("val_loss_bc", metrics["loss_bc"])
        if score < self.best_loss:
            self.best_loss, self.since_best = score, 0
            self.best_state = copy.deepcopy(self.actor.state_dict())
        else:
            self.since_best += 1
        metrics["best_val_loss_bc"] = self.best_loss
        if self.since_best >= self.cfg.patience or iteration + 1 >= self.n_iterations:
            self.done = True
            self.actor.load_state_dict(self.best_state)
        return metrics

    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "optim": self.optim.state_dict(),
                "best_loss": self.best_loss, "best_state": self.best_state, "since_best": self.since_best,
                "done": self.done}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.optim.load_state_dict(state["optim"])
        self.best_loss, self.best_state = state["best_loss"], state["best_state"]
        self.since_best, self.done = state["since_best"], state["done"]
