"""GST's training examples and losses, in-domain image retrieval (IIR) and the attack MLM (chapter 3)."""
