# experiment=smoke with algo=ppo: 4 episodes of 2 epochs.
episodes: 4
ppo_epochs: 2
minibatch_size: 128
