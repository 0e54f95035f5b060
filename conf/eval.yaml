# peg-eval: run a policy on the task; print and save success rate (Wilson 95 % CI),
# insertion time mean/median/p90 (failures at the time limit), jam rate, max contact force
# and penetration as eval.json and eval.md in the run dir; figures and video on request.
#   peg-eval n_episodes=100 policy=scripted|push|random env.clearance_um=10
#   peg-eval checkpoint=outputs/train/<run> n_episodes=100 env.task.start.tilt_range_deg=1
#   peg-eval checkpoint=outputs/train/<run> compare_untrained=true video=true
#   peg-eval sweep=outputs/multirun/train/<date>      # aggregate a peg-train multirun
# See docs/evaluation.md.
defaults:
  - eval_schema
  - env: sim
  - override hydra/job_logging: peg
  - override hydra/help: peg_eval
  - _self_

seed: 0
n_episodes: 20
policy: null          # scripted|push|random; checkpoint=PATH evaluates a trained policy
checkpoint: null      # policy.pt, a peg-train run dir, or a checkpoint file
deterministic: false  # most likely action instead of sampling (trained policies)
compare_untrained: false   # also run an untrained policy of the same architecture (Fig. 9)
plots: true           # fig7_traces.png (+ fig8_training.png, fig9_actions.png) when matplotlib is installed
traces: 5             # episodes whose p_z/roll/pitch traces are kept for Fig. 7
video: false          # video=true: an MP4 (GIF without an encoder) of video_opts.episodes episodes
video_opts:
  episodes: 2
  fps: 25               # frames per simulated second (real time)
  width: 480
  height: 360

hydra:
  job:
    name: peg-eval        # <run dir>/peg-eval.log
  run:
    dir: outputs/eval/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/eval/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
