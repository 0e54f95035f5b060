# experiment=smoke with algo=gail: 4 episodes, a short discriminator and generator schedule,
# from 10 BC epochs on the demos, so that the toy run shows a policy that inserts (from a
# random policy 4 episodes insert nothing: algo.bc_warm_start_epochs=0).
episodes: 4
discriminator_iters: 5
ppo_epochs: 2
minibatch_size: 128
bc_warm_start_epochs: 10
