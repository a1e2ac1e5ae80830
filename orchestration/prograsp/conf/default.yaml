# The laptop run: IM-Dial-sim's train at half the paper's size and 200 records per evaluated split (the
# standard error of an Acc@0.5 near 50% is 3.5 points at 200 records, 7 at 50), small modules. 9.1 min
# on 2 cores with the CLIP cached, measured (docs/prograsp.md).
clip: {pretrained: ela-sim}  # the tiny CLIP pretrained on the sim's pairs (cached; built on first use)
sizes: {train: 200, val: 200, test_seen: 200, test_unseen: 200, test_cluttered: 200}
train: {vg_epochs: 20, dialog_epochs: 12, aint_epochs: 12}  # VG and A-int also read 6 practice dialogs per scene
pragmatic: {rounds: 3}  # T
shard_size: 10
online: {episodes: 200, non_ambiguous: 0.4}  # Table 4.5 on every test-seen scene, 40% reduced to one candidate
seeds: 1  # trainings pooled in the findings; each more adds about 7 minutes (train, check, evaluate, online)
