# @package _global_
# The paper's experiment in simulation: GAIL at 6 µm from 8 scripted demos, 20 training
# episodes, evaluated every episode on 20 fixed held-out starts.
#   peg-train -m experiment=paper seed=0,1,2,3,4
#   peg-train -m experiment=paper algo=bc seed=0,1,2,3,4
env:
  clearance_um: 6.0
n_demos: 8
eval:
  episodes: 20
  every: 1
