# The whole PROGrasp pipeline on tiny data: a test runs it through `ray job submit` (minutes on 2 cores).
sizes: {train: 24, val: 6, test_seen: 4, test_unseen: 4, test_cluttered: 4}
clip: {pretrained: ""}  # a random tiny CLIP: the smoke run checks the plumbing, not the features
train: {vg_epochs: 4, dialog_epochs: 2, aint_epochs: 2, practice: {dialogs: 2}, d_model: 32, n_heads: 2, enc_layers: 1, dec_layers: 1}
pragmatic: {rounds: 3}
eval: {sampling: {max_len: 10}}
sweep_lams: [0.0, 0.5, 0.9, 1.0]
shard_size: 4
online: {episodes: 2, non_ambiguous: 0.5}  # one ambiguous and one non-ambiguous scene, three methods each
