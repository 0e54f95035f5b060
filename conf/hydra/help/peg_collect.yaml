# @package hydra.help
# peg-collect --help (tests/test_cli_help.py checks that every group and choice is listed).
app_name: peg-collect
header: ""
footer: ""
template: |-
  peg-collect: record demonstrations of the peg-in-hole task into a dataset directory,
  from the scripted expert (headless) or from a person driving the peg in MuJoCo's viewer;
  optionally plot an episode like the paper's Fig. 6. A run writes outputs/collect/<date>/.

  Usage:
    peg-collect [GROUP=CHOICE ...] [KEY=VALUE ...]

  Config groups:
    demos=scripted|teleop      the scripted expert (default); teleoperation (needs a display)
    device=keyboard|spacemouse|replay   the teleoperation device (replay: a recorded dataset, headless)
    env=sim|hardware           the simulated 6 µm task (default); the robot through the UDP link
    env/robot=ideal|yrc1000    the cell around the simulated task: ideal (default); a YRC1000 + GP8's errors

  Useful settings (default):
    n_episodes=8                       demonstrations to save
    demos.path=data/demos/scripted     the dataset (appended to when it exists)
    seed=0                             first episode's seed
    demos.expert.epsilon=0.05          the scripted expert's share of random actions
    demos.only_success=true            keep successful episodes only (scripted)
    env.clearance_um=6                 hole width minus peg width, µm
    plot=true plot_episode=0           draw an episode (n_episodes=0: plot only)

  Examples:
    peg-collect demos=scripted n_episodes=8 demos.path=data/demos/scripted
    peg-collect demos=teleop device=keyboard demos.path=data/demos/mine
    peg-collect plot=true n_episodes=0 demos.path=data/demos/scripted plot_episode=0

  Every setting and its default: peg-collect --cfg job. Hydra's own options: peg-collect --hydra-help.
  Guide: docs/demos.md.
