# The whole CLIP-RT ablation on tiny data: a test runs it through `ray job submit` (minutes on 2 cores).
# A random tiny CLIP and one epoch: the smoke run checks the plumbing, not the success rates.
tasks: [point_to, open_drawer]  # one Common, one Novel task
image_size: 64
collect: {episodes: 2, actors: 2}
std: {actors: 2, std: {trajectories: 1, attempts: 1}}
pretrain: {tasks: [point_to, pick_up], scripted_episodes: 1, exploratory_episodes: 1, exploratory_steps: 6}
pretrain_learner: {epochs: 1, batch_size: 8, heldout_fraction: 0.2}
learner: {epochs: 1, batch_size: 8, heldout_fraction: 0.2}
bc: {epochs: 1, batch_size: 8}
eval: {trials: 2, max_steps: 6, actors: 2, frame_every: 0}
