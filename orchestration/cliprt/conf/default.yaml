# The embedded study on one laptop: all 14 tasks, scripted teleoperation + STD, a small convolutional
# CLIP pretrained on the sim's image-caption pairs (ela pretrain-clip builds and caches it). 20 trials
# per task (§5.5 runs 10), the same scene seeds for every variant and the random baseline, so that the
# findings pair 160 Common and 120 Novel trials per claim (docs/cliprt.md has its cost).
tasks: [point_to, pick_up, push_to, place_on, move_onto, slide_to, knock_over, flip,
        hide_under_cup, pour_into_bowl, stamp_next_to, close_laptop, open_drawer, open_trash_can]
image_size: 96
# the wrist camera: on the probe of docs/cliprt.md a policy reads the action from it far better than
# from the front view (held-out top-1 26.8% vs 18.0% for the majority action; front: below it)
camera: wrist
# the sim-pretrained CLIP (resolved to its cached file) with the convolutional tower ela-conv, not the
# ViT ela-tiny of GST and PROGrasp: on the same data CLIP-RT, Passive and BC read the held-out steps
# better from it (CLIP-RT 41.6% vs 29.9%, paired +11.7 [+7.1, +16.5]; docs/cliprt.md, runs 747b6c7b,
# 13beec60)
model: {clip: {name: ela-conv, pretrained: ela-sim}}
# 20 demonstrations per task: CLIP-RT's held-out top-1 41.6% vs the majority action's 20.3% on 462 steps
# (+21.2 [+15.6, +26.8]), STD's gain over Passive +9.3 [+5.2, +13.4] offline (docs/cliprt.md, run 747b6c7b)
collect: {episodes: 20, actors: 2}
std: {actors: 2, std: {trajectories: 2, attempts: 2}}
pretrain: {scripted_episodes: 4, exploratory_episodes: 4, exploratory_steps: 10}
# cosine schedule after warm-up, the logit scale and bias at their own rate (learner.logit_lr)
pretrain_learner: {epochs: 6, batch_size: 32, lr: 3.0e-4, warmup_steps: 40}
learner: {epochs: 8, batch_size: 32, lr: 3.0e-4, warmup_steps: 40}
bc: {epochs: 3, batch_size: 32, threads: 2}  # the stages run one at a time: both cores
eval: {trials: 20, actors: 2, frame_every: 0}
