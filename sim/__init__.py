"""The MuJoCo world: the arm, scenes, rendering, tasks, simulated humans and language actions."""
