"""GST's roles (chapter 3): data, the learner, questioner, teacher, filter, evaluator and their actors."""
