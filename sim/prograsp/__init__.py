"""PROGrasp's simulated world (chapter 4): IM-Dial-sim, intentions, the simulated user and grasping."""
