# The laptop run: IM-Dial-sim at a quarter of the paper's size, small modules (about 10 minutes on 2 cores with the CLIP cached).
clip_pretrain: true  # the tiny CLIP pretrained on the sim's pairs (cached; built on first use)
sizes: {train: 200, val: 50, test_seen: 50, test_unseen: 50, test_cluttered: 50}
train: {vg_epochs: 30, dialog_epochs: 12}
eval: {rounds: 3}
shard_size: 10
online: {episodes: 50, non_ambiguous: 0.4}  # Table 4.5 on every test-seen scene, 40% reduced to one candidate
