# The paper's IM-Dial split sizes (§4.4.1: 400 / 100 / 100 / 100 / 100), T = 3, λ = 0.9, the sim-pretrained CLIP.
# ela's departures stay on (docs/prograsp.md); the paper's modules and Algorithm 1 alone: eval.question_samples=1
# train.aint_belief=false train.aint_discriminative=false train.practice.dialogs=0
sizes: {train: 400, val: 100, test_seen: 100, test_unseen: 100, test_cluttered: 100}
clip: {pretrained: ela-sim}
train: {vg_epochs: 40, dialog_epochs: 20, d_model: 128, enc_layers: 2, dec_layers: 2}
pragmatic: {rounds: 3, lam: 0.9}  # T and λ
sweep_lams: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
actors: 4
online: {episodes: 100, non_ambiguous: 0.4}  # §4.5.2: 100 test-seen scenes, 60 ambiguous / 40 non-ambiguous
