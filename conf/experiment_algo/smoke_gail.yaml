# experiment=smoke with algo=gail: 4 episodes, a short discriminator and generator schedule.
episodes: 4
discriminator_iters: 5
ppo_epochs: 2
minibatch_size: 128
