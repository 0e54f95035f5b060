# @package hydra.help
# peg-eval --help (tests/test_cli_help.py checks that every group and choice is listed).
app_name: peg-eval
header: ""
footer: ""
template: |-
  peg-eval: run a policy on the peg-in-hole task and report its success rate (Wilson 95 %
  interval), insertion times, jams, contact forces and penetration (eval.json, eval.md),
  with the paper's figures 7-9 and optionally a video; or aggregate a peg-train sweep.
  A run writes outputs/eval/<date>/.

  Usage:
    peg-eval [GROUP=CHOICE ...] [KEY=VALUE ...]

  Config groups:
    env=sim|hardware           the simulated 6 µm task (default); the robot through the UDP link
    env/robot=ideal|yrc1000    the cell around the simulated task: ideal (default); a YRC1000 + GP8's errors

  Useful settings (default):
    policy=scripted              scripted (the expert), push (push only) or random
    checkpoint=PATH              a trained policy instead: policy.pt, a run dir or a checkpoint file
    n_episodes=20                episodes, on starts seeded seed, seed+1, ...
    seed=0                       first start's seed (peg-train's held-out starts: seed=1000000)
    env.num_envs=10              simulations stepped together (default: one at a time)
    env.clearance_um=6           hole width minus peg width, µm
    env.task.start.tilt_range_deg=2   start tilt range, ± deg
    deterministic=false          the most likely action instead of sampling (trained policies)
    compare_untrained=true       also an untrained policy of the same architecture (Fig. 9)
    video=true                   an MP4 of video_opts.episodes=2 episodes
    sweep=DIR                    aggregate a peg-train multirun dir instead (like peg-report)

  Examples:
    peg-eval policy=push n_episodes=100 env.num_envs=10
    peg-eval checkpoint=outputs/train/latest n_episodes=20 compare_untrained=true
    peg-eval checkpoint=outputs/train/latest video=true

  Every setting and its default: peg-eval --cfg job. Hydra's own options: peg-eval --hydra-help.
  Guide: docs/evaluation.md.
