"""Pretraining the embedded CLIP: the image-caption pairs and the Learner."""
