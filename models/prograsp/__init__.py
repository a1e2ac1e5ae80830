"""PROGrasp's modules (VG, Q-gen, A-int) and pragmatic inference (chapter 4)."""
