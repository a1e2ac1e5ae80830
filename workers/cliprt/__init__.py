"""CLIP-RT's roles (chapter 5): collection, STD, pretraining data, the learner, policy and sim evaluator."""
