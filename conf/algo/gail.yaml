# GAIL as the paper runs it on the robot: per episode, roll out the policy, train the
# discriminator K = discriminator_iters times on balanced random batches (paper: 100-500),
# score the episode with it, GAE, then ppo_epochs generator epochs over minibatches (the
# paper steps the generator more often than the discriminator; here that is per sample:
# every policy sample is used ppo_epochs (20) times, the discriminator sees 256 random samples
# per side per iteration). About 20 episodes on the robot.
#   algo.discriminator_iters=300 algo.loss.reward_form=gail|log_d|airl
#   algo.loss.gradient_penalty=10 algo.loss.absorbing=true algo.bc_warm_start_epochs=20
#   algo.episodes_per_iter=4 algo.parallel=true algo.policy_buffer=5000 algo.anneal_lr=false
defaults:
  - /_schemas/algo/gail@_here_

episodes: 20
discriminator_iters: 100
ppo_epochs: 20                # generator passes per episode (PPO's 10 learned slower: docs/results.md)
minibatch_size: 256
lr: 3.0e-4
anneal_lr: true               # generator lr decays linearly to 0 over the episodes (constant drifted late: docs/results.md)
discriminator_lr: 1.0e-3
loss:
  reward_form: airl           # discriminator logit: no survival bias on a task that ends at success
  lmbda: 0.5                  # GAE lambda: a dense, action-specific reward (docs/training.md)
  gradient_penalty: 0.0
  absorbing: false
  discriminator_batch_size: 256   # samples per side per discriminator iteration
