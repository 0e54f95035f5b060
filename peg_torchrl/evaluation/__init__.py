"""Evaluation: episode metrics (success with a Wilson interval, insertion times, jams,
contact forces, penetration), loading a policy to evaluate, the paper's figures, videos,
and the aggregation of multirun sweeps.

- :mod:`~peg_torchrl.evaluation.metrics`: :func:`run_episodes`, :func:`summarize`,
  :func:`wilson_interval`, :class:`EpisodeResult`, :class:`Summary`.
- :mod:`~peg_torchrl.evaluation.policies`: :func:`load_eval_policy` (an exported policy, a
  run dir or a checkpoint) and :func:`check_policy_env`.
- :mod:`~peg_torchrl.evaluation.plots`: Fig. 7, 8 and 9 as PNGs (matplotlib, Agg).
- :mod:`~peg_torchrl.evaluation.video`: offscreen MP4/GIF of episodes with an action and
  wrench panel (torchrl's ``VideoRecorder``).
- :mod:`~peg_torchrl.evaluation.report`: a multirun directory as one table and one
  learning-curve plot over seeds.
- :mod:`~peg_torchrl.evaluation.run`: ``peg-eval`` as a plain function.

Only :mod:`metrics` is imported here (the trainers use it); the rest loads on use.
"""

from peg_torchrl.evaluation.metrics import (
    JAM_PROGRESS_MM,
    JAM_WINDOW_S,
    OUTCOMES,
    EpisodeResult,
    Summary,
    contact_normal_force_n,
    episode_outcome,
    insertion_time,
    run_episodes,
    summarize,
    wilson_interval,
)

__all__ = [
    "JAM_PROGRESS_MM",
    "JAM_WINDOW_S",
    "OUTCOMES",
    "EpisodeResult",
    "Summary",
    "contact_normal_force_n",
    "episode_outcome",
    "insertion_time",
    "run_episodes",
    "summarize",
    "wilson_interval",
]
