# The whole GST loop on tiny data: a test runs it through `ray job submit` (minutes on 2 cores).
data: {train: 24, val: 8, test: 8, pool: 24, ood: 12, shard_size: 8, min_objects: 2, max_objects: 4}
clip: {pretrained: ""}  # a random tiny CLIP: the smoke run checks the plumbing, not the features
dialog: {d_model: 64, n_heads: 2, enc_layers: 1, dec_layers: 1, epochs: 2, batch_size: 64, copy: true}
sampling: {max_len: 12}
iterations: 1
iir: {top_m: 16}
rounds: 3
shard_size: 8
samples: 2
judge_images: 8
epsilons: [0.1]
mask_rates: [0.3]
attack_seeds: 1
mlm_steps: 40
