"""Torch models, their losses and the evaluation math."""
