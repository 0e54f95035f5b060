# @package hydra.launcher
# A Slurm cluster through hydra-submitit-launcher (pip install -e '.[sweep]'): each job of a
# peg-train multirun is one Slurm task. Set the partition (and account/qos) of your cluster:
#   peg-train -m hydra/launcher=slurm hydra.launcher.partition=cpu seed=0,1,2,3,4
# Every field of submitit_slurm can be overridden (hydra.launcher.timeout_min=240 ...).
# The jobs read demos.path: record the demonstrations once before the sweep (peg-collect),
# on a filesystem the nodes share.
defaults:
  - submitit_slurm
  - _self_

partition: null        # your cluster's partition (required by most clusters)
timeout_min: 120       # the default 20-episode GAIL run takes ~4 min on 2 cores
cpus_per_task: 2       # one torch thread + the simulation; algo.parallel=true wants more
mem_gb: 8
nodes: 1
tasks_per_node: 1
gpus_per_node: 0
array_parallelism: 64  # at most this many jobs at once
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
setup:                 # shell lines run before each job
  - export MUJOCO_GL=egl
