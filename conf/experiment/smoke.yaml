# @package _global_
# A complete run at toy size (50 µm, a 3 mm deep hole, 2.5 s episodes) for any algo=:
# demos, training, checkpoints, final evaluation, export, plots in a minute or two. The
# algorithm's own smoke sizes come from conf/experiment_algo/smoke_<algo>.yaml.
#   peg-train experiment=smoke
#   peg-train -m experiment=smoke algo=gail,bc,ppo seed=0,1
env:
  task:
    geometry:
      clearance_um: 50.0
      hole_depth_mm: 3.0
    episode:
      time_limit_s: 2.5
demos:
  path: data/demos/smoke_50um_3mm
n_demos: 4
eval:
  episodes: 4
