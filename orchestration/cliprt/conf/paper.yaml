# CLIP-RT as in the paper (PAPER.md §5.3.2): the 1B-parameter open_clip ViT-H/14 at 378 px with the
# DFN-5B weights. Selecting this preset downloads the weights through open_clip on first use
# (ClipConfig.cache_dir); nothing else here needs a network. The paper trains it with a batch of 128
# on four H100s (learner: batch_size=128, num_workers=4, use_gpu=true).
model:
  clip:
    name: ViT-H-14-378-quickgelu  # open_clip architecture
    pretrained: dfn5b  # open_clip tag (Fang et al., 2023)
    image_size: 0  # the architecture's own 378 px
    context_length: 0  # the architecture's own 77 tokens
  action_text: language  # "opaque" for CLIP-RT-Action
  logit_scale_init: 10.0  # SigLIP-style sigmoid init; the backbone's softmax scale (~100) saturates eq. 5.4
  logit_bias_init: -10.0
