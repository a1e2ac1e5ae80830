"""CLIP-RT's language actions and data (chapter 5): the vocabulary, translation, paraphrases and STD."""
