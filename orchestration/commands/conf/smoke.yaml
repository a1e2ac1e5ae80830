# A pretraining that shows the loss going down in a few minutes (the tests' size): 400 scenes, 8 epochs.
data: {n_train_scenes: 400, n_eval_scenes: 100, scenes_per_shard: 20, captions_per_scene: 3}
train: {epochs: 8, warmup_steps: 30}
eval_every: 0
