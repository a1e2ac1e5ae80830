"""The world all three methods share: the arm, scenes and objects, rendering, perception, captions."""
