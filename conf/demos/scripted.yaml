# Headless ScriptedExpert demonstrations. expert.epsilon: probability of a random action
# per step (action noise, so that demonstrations differ); only successful episodes are
# kept unless only_success=false. Attempt a seeds the task and the expert with seed + a.
defaults:
  - /_schemas/demos/scripted@_here_

path: data/demos/scripted
expert:
  epsilon: 0.05
label: executed        # intended: store the expert's action before the noise (DART)
only_success: true
