# @package hydra.help
# peg-train --help (tests/test_cli_help.py checks that every group and choice is listed).
app_name: peg-train
header: ""
footer: ""
template: |-
  peg-train: train a policy for the peg-in-hole task (GAIL by default, BC or PPO) from a
  handful of demonstrations, evaluate it on held-out starts and export it (policy.pt).
  A run writes outputs/train/<date>/ (config, logs, checkpoints, learning curves) and
  points outputs/train/latest at it.

  Usage:
    peg-train [GROUP=CHOICE ...] [KEY=VALUE ...]       one run
    peg-train -m KEY=A,B [KEY=C,D ...]                 a sweep: one job per combination

  Config groups:
    algo=gail|bc|ppo           GAIL as the paper runs it (default); behaviour cloning; PPO on the task reward
    env=sim|hardware           the simulated 6 µm task (default); the robot through the UDP link
    env/robot=ideal|yrc1000    the cell around the simulated task: ideal (default); a YRC1000 + GP8's errors
    experiment=smoke|paper     a complete run at toy size (~20 s); the paper's experiment (eval every episode)
    model=conv|mlp             the paper's convolutional window policy (default); an MLP
    discriminator=mlp          GAIL's discriminator network
    demos=scripted|teleop      demonstrations recorded by the scripted expert (default) or by a person
    logger=csv|tensorboard|wandb   where the scalars go (csv: <run>/logs)
    hydra/launcher=local|slurm parallel sweep jobs on this machine or a Slurm cluster ([sweep] extra)

  Useful settings (default):
    seed=0                          run seed: training starts, sampling, initial weights
    algo.episodes=20                training episodes (gail, ppo; bc trains algo.epochs=200)
    algo.discriminator_iters=100    discriminator steps per episode (gail; the paper: 100-500)
    algo.loss.reward_form=airl      discriminator reward: airl, gail or log_d
    n_demos=8                       demonstrations recorded into demos.path when it holds fewer
    demos.path=data/demos/scripted  the demonstration dataset
    env.clearance_um=6              hole width minus peg width, µm
    env.task.start.tilt_range_deg=2 start tilt range, ± deg (and env.task.start.xy_range_mm=1)
    eval.episodes=20                held-out starts evaluated at the end (eval.every=N: also during)
    env.workers=auto                threads stepping the simulations (results do not depend on it)
    env.randomize.friction=[0.04,0.3]  domain randomisation: any env.robot field drawn per episode
    resume=outputs/train/latest     continue a run from its newest checkpoint
    resume_force=true               ... even across a MuJoCo/torch/numpy/torchrl change (warns)
    progress=false plots=false      no progress lines; no learning-curve PNG

  Examples:
    peg-train                                    GAIL, 20 episodes, 8 scripted demos
    peg-train experiment=smoke algo=bc           a BC run at toy size
    peg-train algo=ppo algo.episodes=200         the RL baseline
    peg-train -m experiment=paper seed=0,1,2,3,4 five seeds, then: peg-report outputs/multirun/train/latest

  Every setting and its default: peg-train --cfg job. Hydra's own options: peg-train --hydra-help.
  Guide: docs/training.md.
