"""The CLIP backbone: open_clip by config, its contrastive loss and its training loop."""
