"""Hydra schema of ``peg-eval`` (``conf/eval.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from peg_torchrl.bounds import SEED, bounded
from peg_torchrl.envs.expert import ExpertConfig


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
    n_episodes: int = bounded(20, ge=1, integer=True, unit="episodes")
    seed: int = bounded(0, **SEED)
    threads: int = bounded(1, ge=1, integer=True)
    progress: bool = True
    plots: bool = True
    traces: int = bounded(5, ge=0, integer=True, unit="episodes")
    video: bool = False
    video_opts: VideoConfig = field(default_factory=VideoConfig)
    sweep: Optional[str] = None
    output: str = "eval.json"
