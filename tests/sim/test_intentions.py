"""The IM-Dial-sim intention table: size, categories known to the sim, phrasings, errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from ela.sim.prograsp.intentions import DEFAULT_PATH, IntentionTableError, load_intentions
from ela.sim.prograsp.sim_user import parse_mention
from ela.sim.world.objects import CATEGORIES


def test_table_has_thirty_intentions_over_known_categories():
    table = load_intentions()
    assert len(table.intentions) >= 30
    for it in table.intentions:
        known = [c for c in it.categories if c in CATEGORIES]
        assert len(set(known)) >= 2, it.id
        assert len(it.phrasings) >= 2, it.id
    assert table.held_out and table.held_out <= set(CATEGORIES)
    assert table.get("thirsty").satisfied_by("bottle") and table.get("write_down").satisfied_by("pen")
    assert set(table.get("battery_low").categories) == {"charger", "battery"}


def test_phrasings_never_name_their_own_categories():
    """An intention-oriented instruction leaves the target's category unsaid (§4.3); Figure 4.1's own
    example says "battery" of the device, not of an object on the table."""
    for it in load_intentions().intentions:
        for text in it.phrasings:
            if text == "My device runs out of battery.":
                continue
            named = set(parse_mention(text).categories)
            assert not named & set(it.categories), (it.id, text)


def test_held_out_categories_leave_every_intention_usable():
    table = load_intentions()
    seen = table.for_split(unseen=False)
    assert len(seen) == len(table.intentions)  # each intention keeps a seen category for training
    unseen = table.for_split(unseen=True)
    assert {c for it in unseen for c in it.categories} >= table.held_out
    assert not set(table.seen_categories()) & table.held_out


def _write(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "intentions.yaml"
    path.write_text(body)
    return path


def test_unknown_category_names_file_intention_and_category(tmp_path):
    path = _write(
        tmp_path,
        "intentions:\n  - id: space_trip\n    categories: [bottle, spaceship]\n"
        "    phrasings: ['I want to fly.']\n",
    )
    with pytest.raises(IntentionTableError) as err:
        load_intentions(path)
    msg = str(err.value)
    assert str(path) in msg and "space_trip" in msg and "spaceship" in msg


_ONE = "intentions:\n  - {id: a, categories: [bottle, can], phrasings: [x]}\n"


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ("intentions:\n  - id: a\n    categories: [bottle]\n    phrasings: ['x']\n", "at least 2"),
        ("intentions:\n  - id: a\n    categories: [bottle, can]\n    phrasings: []\n", "phrasings"),
        (
            "intentions:\n  - {id: a, categories: [bottle, can], phrasings: [x]}\n"
            "  - {id: a, categories: [pen, pencil], phrasings: [y]}\n",
            "more than once",
        ),
        (
            "held_out: [unicorn]\nintentions:\n  - {id: a, categories: [bottle, can], phrasings: [x]}\n",
            "unicorn",
        ),
        ("held_out: [pen]\nintentions:\n  - {id: a, categories: [bottle, can], phrasings: [x]}\n", "pen"),
        ("intentions: 3\n", "'intentions' list"),
    ],
)
def test_malformed_tables_are_rejected(tmp_path, body, needle):
    path = _write(tmp_path, body)
    with pytest.raises(IntentionTableError, match=needle) as err:
        load_intentions(path)
    assert str(path) in str(err.value)


def test_default_path_is_the_packaged_table():
    assert DEFAULT_PATH.is_file()
    assert load_intentions(DEFAULT_PATH).path == str(DEFAULT_PATH)
