"""Language teleoperation: rule translator, LLM translator on a real local HTTP server, paraphrases."""

from __future__ import annotations

import random
import warnings

import numpy as np
import pytest

from ela.sim.cliprt.actions import Vocabulary
from ela.sim.cliprt.llm_translate import (
    TELEOP_PROMPT,
    LLMAnswerError,
    LLMFallbackWarning,
    LLMRequestError,
    LLMTranslator,
    LLMTranslatorConfig,
    fill_prompt,
    make_translator,
    parse_command,
)
from ela.sim.cliprt.paraphrase_gen import FIG_5_3, generate
from ela.sim.cliprt.paraphrases import Paraphrases
from ela.sim.cliprt.translate import RuleTranslator, UntranslatedPhraseWarning

# ---- RuleTranslator ----

FIG_5_4_EXAMPLES = [
    ("move to the right", [0.0, -0.1, 0.0, 0.0, 0.0, 0.0, 0.0]),
    ("move forward a bit", [0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    ("lower arm a tiny bit", [0.0, 0.0, -0.01, 0.0, 0.0, 0.0, 0.0]),
    ("raise arm up a lot", [0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0]),
    ("roll arm to the left a bit", [0.0, 0.0, 0.0, 15.0, 0.0, 0.0, 0.0]),
    ("tilt end effector up a lot", [0.0, 0.0, 0.0, 0.0, -90.0, 0.0, 0.0]),
    ("yaw arm to the left a tiny bit", [0.0, 0.0, 0.0, 0.0, 0.0, -5.0, 0.0]),
    ("rotate gripper 45 degrees clockwise", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 45.0]),
    ("close the gripper ", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
]


@pytest.mark.parametrize(("text", "expected"), FIG_5_4_EXAMPLES)
def test_fig_5_4_examples_exactly(text, expected):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert RuleTranslator().translate(text) == expected


def test_gripper_is_a_separate_channel():
    rules = RuleTranslator()
    assert rules.translate_full("close the gripper ").gripper == 0.0
    assert rules.translate_full("Open the gripper, please.").gripper == 1.0
    assert rules.translate_full("release your grip").gripper == 1.0
    assert rules.translate_full("move to the right").gripper is None


@pytest.mark.parametrize(
    ("text", "axis", "value"),
    [
        ("go left 3 cm", 1, 0.03),
        ("move the arm up by 20 mm", 2, 0.02),
        ("rotate the gripper 30 degrees counterclockwise", 6, -30.0),
        ("a little higher", 2, 0.05),
        ("shift backwards a lot", 0, -0.2),
        ("nudge the arm left a centimetre", 1, 0.01),
        ("go up 10 cm", 2, 0.1),
        ("Move the arm forward by 0.15 m.", 0, 0.15),
        ("bring the gripper toward me five centimeters", 0, -0.05),
        ("drop down 2cm", 2, -0.02),
        ("go right by two inches", 1, -0.0508),
        ("slightly to the right", 1, -0.01),
        ("roll the wrist anti-clockwise by forty-five degrees", 3, -45.0),
        ("roll right", 3, -45.0),
        ("tilt down a bit", 4, 15.0),
        ("pitch the end effector up 10°", 4, -10.0),
        ("turn right a quarter turn", 5, 90.0),
        ("yaw counter clockwise 20 degrees", 5, -20.0),
        ("swivel left by 0.5 rad", 5, -28.647890),
        ("twist the gripper to the right a tiny bit", 6, 5.0),
        ("okay, now move left, about 4 cm", 1, 0.04),
        ("move left by -5 cm", 1, -0.05),
        ("wrist 30 degrees clockwise", 6, 30.0),
        ("Move the gripper 2.5 cm to the right!", 1, -0.025),
        ("lower the arm by half a centimetre", 2, -0.005),
        ("move the arm downward by twenty five millimetres", 2, -0.025),
        ("go further left", 1, 0.1),
    ],
)
def test_many_phrasings(text, axis, value):
    expected = [0.0] * 7
    expected[axis] = value
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = RuleTranslator().translate(text)
    assert got == pytest.approx(expected, abs=1e-6)


def test_compound_supervision_adds_its_clauses():
    got = RuleTranslator().translate("move forward 5 cm and then left 2 cm")
    assert got == pytest.approx([0.05, 0.02, 0, 0, 0, 0, 0])


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("what a nice day", "no direction or axis"),
        ("move the arm 5 cm", "no direction"),
        ("roll the arm 15 degrees", "rotation with no direction"),
        ("move left 7", "no unit"),
        ("move left 30 degrees", "not a distance"),
        ("move up or down", "contradict"),
        ("don't go left", "negated"),
        ("stop", "negated"),
    ],
)
def test_irrelevant_phrases_give_zeros_and_a_warning_naming_them(text, reason):
    with pytest.warns(UntranslatedPhraseWarning, match=reason) as caught:
        got = RuleTranslator().translate_full(text)
    assert got.command == (0.0,) * 7 and got.is_zero
    assert got.unknown
    assert any(got.unknown[0] in str(w.message) for w in caught)


def test_irrelevant_clause_does_not_spoil_the_rest():
    with pytest.warns(UntranslatedPhraseWarning, match="sing a song"):
        got = RuleTranslator().translate_full("sing a song; then go up 3 cm")
    assert got.command == pytest.approx((0, 0, 0.03, 0, 0, 0, 0))
    assert got.unknown == ["sing a song"]


def test_angles_are_clamped_to_the_prompt_range():
    assert RuleTranslator().translate("yaw right 120 degrees")[5] == 90.0


def test_translation_finds_its_vocabulary_action():
    vocab, rules = Vocabulary.default(), RuleTranslator()
    assert vocab.nearest(rules.translate_full("a little higher").vocab_delta).text == "raise arm up by 5cm"
    assert vocab.nearest(rules.translate_full("grab it").vocab_delta).text == "close gripper"
    assert vocab.nearest(rules.translate_full("yaw left a tiny bit").vocab_delta).id == 43


def test_fig_5_3_texts_give_the_vocabulary_deltas():
    vocab = Vocabulary.default()
    assert vocab.texts == list(FIG_5_3)
    for action in vocab.actions:
        got = RuleTranslator().translate_full(action.text)
        assert got.command == pytest.approx((*action.delta[:6], 0.0), abs=1e-9), action.text
        assert got.gripper == action.delta[6], action.text


# ---- the paraphrase table ----


@pytest.fixture(scope="module")
def table() -> Paraphrases:
    return Paraphrases.load()


def test_table_covers_the_vocabulary(table):
    vocab = Vocabulary.default()
    assert len(table) == 50 and table.total >= 750
    for action in vocab.actions:
        entry = table[action.id]
        assert entry.text == action.text
        assert entry.arm == pytest.approx(action.delta[:6])
        assert entry.gripper == action.delta[6]
        assert len(entry.paraphrases) >= 15
        assert len(set(entry.paraphrases)) == len(entry.paraphrases)
        assert action.text not in entry.paraphrases


def test_every_paraphrase_translates_back_to_its_action(table):
    rules = RuleTranslator()
    wrong = []
    with warnings.catch_warnings():
        warnings.simplefilter("error", UntranslatedPhraseWarning)
        for entry in table.entries.values():
            for text in entry.paraphrases:
                got = rules.translate_full(text)
                if got.command != pytest.approx((*entry.arm, 0.0), abs=1e-9) or got.gripper != entry.gripper:
                    wrong.append((entry.id, text, got))
    assert wrong == []


def test_paraphrases_are_varied(table):
    first_words = {p.split()[0] for e in table.entries.values() for p in e.paraphrases}
    assert len(first_words) >= 30
    units = " ".join(table[5].paraphrases)  # forward 5 cm
    assert "cm" in units and ("mm" in units or " m" in units or "centimet" in units)


def test_committed_table_is_what_the_generator_makes(table):
    assert generate(seed=0, per_action=18).entries == table.entries


def test_sample_is_seeded(table):
    a = [table.sample(7, random.Random(3)) for _ in range(3)]
    assert a[0] == a[1] == a[2] and a[0] in table[7].paraphrases
    rng = np.random.default_rng(0)
    drawn = {table.sample(7, rng) for _ in range(200)}
    assert drawn == set(table[7].paraphrases)


def test_split_holds_out_disjoint_sets(table):
    kept, held = table.split(0.2, seed=1)
    for aid, entry in table.entries.items():
        k, h = set(kept[aid].paraphrases), set(held[aid].paraphrases)
        assert not k & h and k | h == set(entry.paraphrases)
        assert len(h) == round(0.2 * len(entry.paraphrases))
    again_kept, _ = table.split(0.2, seed=1)
    assert again_kept.entries == kept.entries
    other_kept, _ = table.split(0.2, seed=2)
    assert other_kept.entries != kept.entries
    none_kept, none_held = table.split(0.0, seed=0)
    assert none_kept.total == table.total and len(none_held) == 0
    with pytest.raises(ValueError, match="holdout_fraction=1.0"):
        table.split(1.0, seed=0)


def test_load_errors_name_file_and_entry(tmp_path):
    bad = tmp_path / "p.yaml"
    bad.write_text("actions:\n  3: {text: x, arm: [0, 0, 0], gripper: null, paraphrases: [a]}\n")
    with pytest.raises(ValueError, match=r"p\.yaml: actions\[3\]\.arm: expected 6 numbers"):
        Paraphrases.load(bad)
    bad.write_text("actions:\n  3: {text: x, arm: [0, 0, 0, 0, 0, 0]}\n")
    with pytest.raises(ValueError, match=r"missing keys \['gripper', 'paraphrases'\]"):
        Paraphrases.load(bad)
    with pytest.raises(KeyError, match="no paraphrases for action id 99"):
        Paraphrases.load()[99]


def test_write_then_load_round_trips(table, tmp_path):
    path = tmp_path / "out.yaml"
    table.write(path)
    assert Paraphrases.load(path).entries == table.entries


# ---- LLMTranslator against a real HTTP server on 127.0.0.1 ----


def _translator(chat, monkeypatch, **overrides) -> LLMTranslator:
    monkeypatch.setenv("ELA_TEST_LLM_KEY", "sk-test-123")
    cfg = dict(base_url=chat.base_url, model="tiny-teleop", api_key_env="ELA_TEST_LLM_KEY")
    cfg.update(overrides)
    return LLMTranslator(LLMTranslatorConfig(**cfg))


def test_prompt_is_fig_5_4():
    assert TELEOP_PROMPT.startswith("You are a generalist agent who can control a physical robot arm")
    assert "4. Positive rotation values represent clockwise rotation" in TELEOP_PROMPT
    assert "6. tilt end effector up a lot: [0.0, 0.0, 0.0, 0.0, -90.0, 0.0, 0.0]" in TELEOP_PROMPT
    assert TELEOP_PROMPT.count("{supervision}") == 1
    assert fill_prompt("go up").endswith("for the natural language supervision, go up.")


def test_good_answer_and_the_request(chat, monkeypatch):
    chat.content = "[0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]"
    got = _translator(chat, monkeypatch).translate("shift left a bit")
    assert got == [0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
    (req,) = chat.requests
    assert req["path"] == "/v1/chat/completions"
    assert req["body"]["model"] == "tiny-teleop"
    assert req["body"]["messages"] == [{"role": "user", "content": fill_prompt("shift left a bit")}]
    assert req["headers"]["Authorization"] == "Bearer sk-test-123"


def test_answer_with_prose_around_the_list_and_gripper_from_rules(chat, monkeypatch):
    chat.content = "Sure! The command is [0, 0, 0, 0, 0, 0, 0]."
    got = _translator(chat, monkeypatch).translate_full("close the gripper")
    assert got.command == (0.0,) * 7 and got.gripper == 0.0


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("I would move the arm left.", "no \\[...\\] list"),
        ("[0.0, 0.1, 0.0]", "has 3 numbers, expected 7"),
        ("[0.0, left, 0.0, 0.0, 0.0, 0.0, 0.0]", "non-number"),
        ("[0.0, 0.9, 0.0, 0.0, 0.0, 0.0, 0.0]", "dy=0.9 is outside"),
        ("[0.0, 0.0, 0.0, 0.0, 0.0, 135.0, 0.0]", "dyaw=135.0 is outside"),
    ],
)
def test_bad_answers_raise_with_the_raw_answer(chat, monkeypatch, content, message):
    chat.content = content
    with pytest.raises(LLMAnswerError, match=message) as info:
        _translator(chat, monkeypatch).translate("move left")
    assert info.value.raw == content


def test_body_without_choices_is_an_answer_error(chat, monkeypatch):
    chat.raw_body = '{"error": "no model"}'
    with pytest.raises(LLMAnswerError, match="choices") as info:
        _translator(chat, monkeypatch).translate("move left")
    assert "no model" in info.value.raw


def test_slow_answer_times_out(chat, monkeypatch):
    chat.delay_s = 2.0
    with pytest.raises(LLMRequestError, match="no answer within 0.2 s"):
        _translator(chat, monkeypatch, timeout_s=0.2).translate("move left")


def test_http_500_is_a_request_error(chat, monkeypatch):
    chat.status, chat.raw_body = 500, '{"error": "overloaded"}'
    with pytest.raises(LLMRequestError, match="HTTP 500") as info:
        _translator(chat, monkeypatch).translate("move left")
    assert info.value.status == 500 and "overloaded" in info.value.raw


def test_fallback_to_rules_when_configured(chat, monkeypatch):
    chat.status, chat.raw_body = 500, "{}"
    translator = _translator(chat, monkeypatch, fallback_to_rules=True)
    with pytest.warns(LLMFallbackWarning, match="using the rule translator"):
        got = translator.translate("go left 3 cm")
    assert got == pytest.approx([0.0, 0.03, 0, 0, 0, 0, 0])
    chat.status, chat.raw_body, chat.content = 200, None, "[9, 9, 9, 9, 9, 9, 9]"
    with pytest.warns(LLMFallbackWarning, match="dx=9.0 is outside"):
        assert translator.translate("raise the arm a lot") == pytest.approx([0, 0, 0.2, 0, 0, 0, 0])


def test_no_key_no_authorization_header(chat, monkeypatch):
    monkeypatch.delenv("ELA_TEST_NO_KEY", raising=False)
    _translator(chat, monkeypatch, api_key_env="ELA_TEST_NO_KEY").translate("move left")
    assert "Authorization" not in chat.requests[0]["headers"]


def test_base_url_must_be_http():
    with pytest.raises(ValueError, match="base_url='file:///etc'"):
        LLMTranslator(LLMTranslatorConfig(base_url="file:///etc")).translate("move left")


def test_parse_command_rejects_non_finite():
    with pytest.raises(LLMAnswerError, match="outside"):
        parse_command("[nan, 0, 0, 0, 0, 0, 0]")
    assert parse_command("[0.1, -0.2, 0.05, 90, -90, 0, 45]") == (0.1, -0.2, 0.05, 90.0, -90.0, 0.0, 45.0)


def test_make_translator_names_the_known_kinds():
    assert isinstance(make_translator("rules"), RuleTranslator)
    cfg = LLMTranslatorConfig(model="m")
    assert make_translator("llm", cfg).config is cfg
    with pytest.raises(ValueError, match=r"kind='gpt': expected one of \['rules', 'llm'\]"):
        make_translator("gpt")


def test_generator_command_line_writes_a_loadable_table(tmp_path, capsys):
    from ela.sim.cliprt.paraphrase_gen import main

    out = tmp_path / "p.yaml"
    assert main(["--seed", "1", "--per-action", "15", "--out", str(out)]) == 0
    table = Paraphrases.load(out)
    assert table.total == 750 and "wrote 750 paraphrases of 50 actions" in capsys.readouterr().out
