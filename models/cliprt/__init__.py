"""CLIP-RT's model, its contrastive imitation loss and the BC baseline (chapter 5)."""
