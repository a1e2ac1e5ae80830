# The overnight (or GPU) pretraining of the embedded CLIP: five times the scenes, twice the epochs.
# `ela pretrain-clip --preset long` (add train.device=cuda on a GPU); jobs use it with
# clip.pretrained=ela-sim-long. Cached by config under $ELA_HOME/checkpoints/clip/ like the default.
data: {n_train_scenes: 6000}
train: {epochs: 40, warmup_steps: 500}
eval_every: 5
