"""Move (Sec. 5.4.1, 9): pick the object up and put it down on another one (a plate or a book)."""

from __future__ import annotations

from ela.sim.tasks.place_on import PlaceOn


class MoveOnto(PlaceOn):
    name = "move_onto"
    max_steps = 40
    held_categories = ("cup", "dice", "block", "can", "stamp")
    target_categories = ("plate", "book")
    verb = "move"
    starts_held = False
    margin = 0.03
