# The overnight (or GPU) pretraining of the embedded CLIP: four times the default's scenes, twice its
# epochs (about 14,000 steps). `ela pretrain-clip --preset long` (add train.device=cuda on a GPU); jobs
# use it with clip.pretrained=ela-sim-long. Cached by config under $ELA_HOME/checkpoints/clip/ like the
# default.
data: {n_train_scenes: 19200}
train: {epochs: 12, warmup_steps: 500}
eval_every: 2
