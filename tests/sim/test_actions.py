"""The language action vocabulary (Fig. 5.3), chosen by file and kept as records, and the one delta ->
action conversion in both unit systems (the 7-D -> supervision conversion of Sec. 5.3.2)."""

import math

import pytest

from ela.sim.cliprt.actions import DEFAULT_YAML, Action, Vocabulary, load_vocabulary, oxe_to_vocab


@pytest.fixture(scope="module")
def vocab():
    return Vocabulary.default()


def supervision_from_delta(delta) -> int | None:
    """The supervision id of an Open X-Embodiment 7-D action (m, rad, gripper change), or None."""
    action = Vocabulary.default().nearest(delta, units="oxe", allow_none=True)
    return None if action is None else action.id


def test_fifty_entries_in_figure_order(vocab):
    assert len(vocab) == 50
    assert [a.id for a in vocab.actions] == list(range(50))
    spot = {
        0: ("move arm back by 20cm", (-0.2, 0, 0, 0, 0, 0, None)),
        7: ("move arm forward by 20cm", (0.2, 0, 0, 0, 0, 0, None)),
        10: ("move arm to the right by 5cm", (0, -0.05, 0, 0, 0, 0, None)),
        12: ("move arm to the left by 1cm", (0, 0.01, 0, 0, 0, 0, None)),
        16: ("lower arm by 20cm", (0, 0, -0.2, 0, 0, 0, None)),
        23: ("raise arm up by 20cm", (0, 0, 0.2, 0, 0, 0, None)),
        24: ("roll arm 90 degrees counterclockwise", (0, 0, 0, -90, 0, 0, None)),
        31: ("roll arm 90 degrees clockwise", (0, 0, 0, 90, 0, 0, None)),
        32: ("tilt arm up 90 degrees", (0, 0, 0, 0, -90, 0, None)),
        39: ("tilt arm down 90 degrees", (0, 0, 0, 0, 90, 0, None)),
        43: ("yaw arm 5 degrees counterclockwise", (0, 0, 0, 0, 0, -5, None)),
        44: ("yaw arm 5 degrees clockwise", (0, 0, 0, 0, 0, 5, None)),
        48: ("close gripper", (0, 0, 0, 0, 0, 0, 0.0)),
        49: ("open gripper", (0, 0, 0, 0, 0, 0, 1.0)),
    }
    for i, (text, delta) in spot.items():
        assert vocab[i].text == text
        assert (
            vocab[i].delta == pytest.approx(delta)
            if delta[6] is not None
            else vocab[i].delta[:6] == delta[:6]
        )
        assert (vocab[i].delta[6] is None) == (delta[6] is None)
    assert vocab.texts[3] == "move arm back by 1cm"
    assert vocab.by_text["tilt arm up 45 degrees"].id == 33


def test_action_is_a_frozen_value(vocab):
    a = vocab[5]
    assert a == Action(5, "move arm forward by 5cm", (0.05, 0.0, 0.0, 0.0, 0.0, 0.0, None))
    with pytest.raises(AttributeError):
        a.text = "x"
    assert (a.axis, a.amount) == ("x", 0.05)
    assert vocab[48].axis == "gripper" and vocab[48].amount == 0.0


def test_nearest_inverts_every_delta(vocab):
    for a in vocab.actions:
        assert vocab.nearest(a.delta).id == a.id
    assert vocab.nearest([0.04, 0.0, 0.0, 0, 0, 0, None]).text == "move arm forward by 5cm"
    assert vocab.nearest([0, 0, 0, 0, 0, 0, 0.2]).text == "close gripper"


def test_supervision_from_delta_each_axis_and_sign():
    deg = math.radians
    cases = [
        ((-0.2, 0, 0, 0, 0, 0, 0), 0),
        ((0.012, 0, 0, 0, 0, 0, 0), 4),
        ((0.08, 0, 0, 0, 0, 0, 0), 6),  # nearer 10 cm than 5 cm
        ((0, -0.1, 0, 0, 0, 0, 0), 9),
        ((0, 0.2, 0, 0, 0, 0, 0), 15),
        ((0, 0, -0.05, 0, 0, 0, 0), 18),
        ((0, 0, 0.01, 0, 0, 0, 0), 20),
        ((0, 0, 0, deg(-90), 0, 0, 0), 24),
        ((0, 0, 0, deg(14), 0, 0, 0), 29),
        ((0, 0, 0, 0, deg(-45), 0, 0), 33),
        ((0, 0, 0, 0, deg(5), 0, 0), 36),
        ((0, 0, 0, 0, 0, deg(90), 0), 40),  # right-handed yaw = counterclockwise from above
        ((0, 0, 0, 0, 0, deg(-15), 0), 45),
    ]
    vocab = Vocabulary.default()
    for delta, want in cases:
        assert supervision_from_delta(delta) == want, (delta, vocab[want].text)


def test_supervision_dominant_entry_uses_the_position_weight():
    # 0.05 m weighs like 0.39 rad; a 0.3 rad roll loses, a 0.5 rad roll wins
    assert supervision_from_delta((0.05, 0, 0, 0.3, 0, 0, 0)) == 5
    assert supervision_from_delta((0.05, 0, 0, 0.5, 0, 0, 0)) == 29  # 28.6 deg: nearest step 15


def test_gripper_change_takes_precedence():
    assert supervision_from_delta((0.2, 0, 0, 0, 0, 0, 1)) == 49
    assert supervision_from_delta((0, 0, -0.1, 0, 0, 0, -1)) == 48


def test_below_threshold_has_no_supervision():
    assert supervision_from_delta((0.004, -0.003, 0.001, 0.02, 0.0, 0.01, 0)) is None
    assert supervision_from_delta((0.006, 0, 0, 0, 0, 0, 0)) == 4


def test_supervision_rejects_bad_input():
    with pytest.raises(ValueError, match="7 finite"):
        supervision_from_delta((0.1, 0, 0))
    with pytest.raises(ValueError, match="7 finite"):
        supervision_from_delta((math.nan, 0, 0, 0, 0, 0, 0))
    with pytest.raises(ValueError, match=r"units='radians'.*'vocab', 'oxe'"):
        Vocabulary.default().nearest((0.1, 0, 0, 0, 0, 0, None), units="radians")


def test_one_conversion_in_both_units_gives_the_same_action(vocab):
    """A 15 deg clockwise yaw and a 5 cm move left, in the vocabulary's units and in OXE's."""
    yaw = vocab.by_text["yaw arm 15 degrees clockwise"]
    assert vocab.nearest((0, 0, 0, 0, 0, 14.0, None), units="vocab") == yaw
    assert vocab.nearest((0, 0, 0, 0, 0, math.radians(-14.0), 0), units="oxe") == yaw  # right-handed
    assert oxe_to_vocab((0, 0.05, 0, 0, 0, math.radians(-14.0), 1)) == pytest.approx(
        (0, 0.05, 0, 0, 0, 14, 1)
    )
    assert vocab.nearest((0.001, 0, 0, 0, 0, 0, None)).text == "move arm forward by 1cm"  # always an action
    assert vocab.nearest((0.001, 0, 0, 0, 0, 0, None), allow_none=True) is None  # still is nearer


def test_gripper_ids_and_count_come_from_the_vocabulary(vocab, tmp_path):
    assert (vocab.close_id, vocab.open_id, len(vocab)) == (48, 49, 50)
    path = tmp_path / "small.yaml"
    path.write_text(
        "actions:\n"
        '  - {id: 7, text: "let go", delta: [0, 0, 0, 0, 0, 0, 1]}\n'
        '  - {id: 3, text: "nudge left", delta: [0, 0.02, 0, 0, 0, 0, null]}\n'
        '  - {id: 20, text: "grab", delta: [0, 0, 0, 0, 0, 0, 0]}\n'
    )
    small = load_vocabulary(path)
    assert (small.close_id, small.open_id, len(small), small.ids) == (20, 7, 3, [7, 3, 20])
    assert small.nearest((0, 0, 0, 0, 0, 0, 1.0), units="oxe").id == 7  # opened: "let go"
    assert load_vocabulary(str(path)) is small and load_vocabulary() is Vocabulary.default()
    assert Vocabulary.default().source == str(DEFAULT_YAML)


def test_records_round_trip_and_errors_name_their_source(vocab):
    again = Vocabulary.from_records(vocab.records(), source="ckpt.pt")
    assert again.actions == vocab.actions and again.source == "ckpt.pt"
    with pytest.raises(ValueError, match=r"ckpt\.pt: actions\[0\]: id=-1"):
        Vocabulary.from_records([{"id": -1, "text": "x", "delta": [0] * 7}], source="ckpt.pt")
    with pytest.raises(ValueError, match=r"ckpt\.pt: expected a non-empty list"):
        Vocabulary.from_records([], source="ckpt.pt")
    with pytest.raises(KeyError, match=r"no action id 99; known ids \[0, 1, 2"):
        vocab[99]


def test_user_vocabulary_from_yaml(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text('actions:\n  - {id: 0, text: "nudge left", delta: [0, 0.02, 0, 0, 0, 0, null]}\n')
    v = Vocabulary.from_yaml(path)
    assert v.texts == ["nudge left"] and v.nearest([0, 0.03, 0, 0, 0, 0, None]).id == 0


@pytest.mark.parametrize(
    "body, match",
    [
        ("nothing: 1\n", "top-level key 'actions'"),
        ('actions:\n  - {id: -3, text: "a", delta: [0, 0, 0, 0, 0, 0, null]}\n', r"actions\[0\]: id=-3"),
        (
            'actions:\n  - {id: 4, text: "a", delta: [0, 0, 0, 0, 0, 0, null]}\n'
            '  - {id: 4, text: "b", delta: [0, 0, 0, 0, 0, 0, 1]}\n',
            r"ids \[4\] appear twice",
        ),
        ('actions:\n  - {id: 0, text: "a", delta: [0, 0]}\n', "list of 7"),
        ('actions:\n  - {id: 0, text: "a", delta: [0, 0, .nan, 0, 0, 0, null]}\n', r"delta\[2\]"),
        ('actions:\n  - {id: 0, text: "a", delta: [0, 0, 0, 0, 0, 0, 5]}\n', r"delta\[6\]=5"),
    ],
)
def test_bad_yaml_names_file_and_entry(tmp_path, body, match):
    path = tmp_path / "bad.yaml"
    path.write_text(body)
    with pytest.raises(ValueError, match=match) as err:
        Vocabulary.from_yaml(path)
    assert str(path) in str(err.value)
