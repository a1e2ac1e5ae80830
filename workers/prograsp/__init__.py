"""PROGrasp's roles (chapter 4): module training, offline target discovery, the online grasp evaluator."""
