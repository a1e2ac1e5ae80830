import json

import pytest

from ela.platform.visdial import (
    NUM_OPTIONS,
    DenseAnnotation,
    Dialog,
    Round,
    VisDialFormatError,
    read_dense,
    read_dense_rounds,
    read_dialogs,
    write_dense,
    write_dialogs,
)


def _dialog(image_id: int, n_rounds: int = 3) -> Dialog:
    rounds = []
    for r in range(n_rounds):
        options = [f"answer {image_id}-{r}-{k}" for k in range(NUM_OPTIONS)]
        rounds.append(Round(question=f"is there a mug {r}?", answer=options[r], options=options, gt_index=r))
    return Dialog(image_id=image_id, caption=f"a table with {image_id} things", rounds=rounds)


def test_round_trip_keeps_every_field(tmp_path):
    dialogs = [_dialog(1), _dialog(2)]
    path = write_dialogs(tmp_path / "val.json", dialogs, split="val")
    back = read_dialogs(path)
    assert back == dialogs
    doc = json.loads(path.read_text())
    assert doc["split"] == "val"
    # questions are deduplicated into the index list: 3 distinct question texts over 2 dialogs
    assert len(doc["data"]["questions"]) == 3
    first = doc["data"]["dialogs"][0]["dialog"][0]
    assert doc["data"]["answers"][first["answer_options"][first["gt_index"]]] == "answer 1-0-0"


def test_test_split_round_without_answer(tmp_path):
    dialog = _dialog(7, 2)
    dialog.rounds[-1].answer = None
    dialog.rounds[-1].gt_index = None
    back = read_dialogs(write_dialogs(tmp_path / "test.json", [dialog], split="test"))
    assert back[0].rounds[-1].answer is None and back[0].rounds[-1].options is not None


def _write_raw(tmp_path, mutate):
    path = write_dialogs(tmp_path / "raw.json", [_dialog(5)])
    doc = json.loads(path.read_text())
    mutate(doc)
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda d: d["data"].pop("answers"), "data.answers"),
        (lambda d: d["data"]["dialogs"][0].pop("caption"), "missing key 'caption'"),
        (lambda d: d["data"]["dialogs"][0]["dialog"][1].update(question=999), "question index 999"),
        (lambda d: d["data"]["dialogs"][0]["dialog"][2]["answer_options"].pop(), "got 99"),
        (lambda d: d["data"]["dialogs"][0]["dialog"][0].update(gt_index=100), "gt_index must be in 0..99"),
    ],
)
def test_malformed_file_names_file_dialog_and_field(tmp_path, mutate, expected):
    path = _write_raw(tmp_path, mutate)
    with pytest.raises(VisDialFormatError) as err:
        read_dialogs(path)
    message = str(err.value)
    assert str(path) in message and expected in message
    if "dialogs" not in expected and "data." not in expected:
        assert "image_id 5" in message


@pytest.mark.parametrize(
    ("mutate", "where", "expected"),
    [
        (lambda d: d["data"]["dialogs"][0].update(image_id="abc"), "dialog 0 (image_id 'abc')",
         "image_id must be an integer >= 0, got 'abc'"),
        (lambda d: d["data"]["dialogs"][0].update(image_id=-1), "dialog 0 (image_id -1)",
         "image_id must be an integer >= 0, got -1"),
        (lambda d: d["data"]["dialogs"][0].update(image_id=2.5), "dialog 0 (image_id 2.5)",
         "image_id must be an integer >= 0, got 2.5"),
        (lambda d: d["data"]["dialogs"][0].update(caption=7), "dialog 0 (image_id 5)",
         "'caption' must be a string, got 7"),
        (lambda d: d["data"]["dialogs"][0]["dialog"][0].update(gt_index=True),
         "dialog 0 (image_id 5), round 1", "gt_index must be in 0..99, got True"),
        (lambda d: d["data"]["answers"].__setitem__(3, 5), "data.answers[3]", "must be a string, got 5"),
    ],
)  # fmt: skip
def test_wrong_types_name_file_dialog_and_field(tmp_path, mutate, where, expected):
    path = _write_raw(tmp_path, mutate)
    with pytest.raises(VisDialFormatError) as err:
        read_dialogs(path)
    assert str(err.value) == f"{path}: {where}: {expected}"


@pytest.mark.parametrize("reader", [read_dialogs, read_dense])
def test_a_file_that_is_not_utf8_is_named(tmp_path, reader):
    path = tmp_path / "latin1.json"
    path.write_bytes('{"caption": "caf\u00e9"}'.encode("latin-1"))
    with pytest.raises(VisDialFormatError, match=r"latin1.json: not UTF-8 text \(byte 16"):
        reader(path)


def test_dense_round_trip_and_train_sample_key(tmp_path):
    relevance = [0.0] * NUM_OPTIONS
    relevance[3], relevance[10] = 1.0, 0.5
    path = write_dense(tmp_path / "dense.json", [DenseAnnotation(4, 2, relevance)])
    assert read_dense(path)[4] == DenseAnnotation(4, 2, relevance)
    # the official train sample names the list "relevance"
    (tmp_path / "train_dense.json").write_text(
        json.dumps([{"image_id": 9, "round_id": 1, "relevance": relevance}])
    )
    assert read_dense(tmp_path / "train_dense.json")[9].relevance[10] == 0.5


def test_dense_on_every_round_reads_by_image_and_round(tmp_path):
    rounds = [DenseAnnotation(4, r, [float(r == k) for k in range(NUM_OPTIONS)]) for r in (1, 2, 3)]
    path = write_dense(tmp_path / "dense.json", [*rounds, DenseAnnotation(5, 1, rounds[0].relevance)])
    dense = read_dense_rounds(path)
    assert sorted(dense) == [(4, 1), (4, 2), (4, 3), (5, 1)] and dense[4, 2] == rounds[1]
    write_dense(path, [rounds[0], rounds[0]])
    with pytest.raises(VisDialFormatError, match="annotation 1 .*round_id 1 is annotated twice"):
        read_dense_rounds(path)


def test_dense_errors(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps([{"image_id": 1, "round_id": 0, "gt_relevance": [0.0] * NUM_OPTIONS}]))
    with pytest.raises(VisDialFormatError, match="round_id must be a 1-based"):
        read_dense(path)
    path.write_text(json.dumps([{"image_id": 1, "round_id": 1, "gt_relevance": [0.0] * 5}]))
    with pytest.raises(VisDialFormatError, match="image_id 1.*100 values"):
        read_dense(path)
    with pytest.raises(VisDialFormatError, match="no such file"):
        read_dense(tmp_path / "missing.json")
    path.write_text(json.dumps([{"image_id": "abc", "round_id": 1, "gt_relevance": [0.0] * NUM_OPTIONS}]))
    with pytest.raises(VisDialFormatError, match=r"annotation 0 \(image_id 'abc'\): image_id must be an int"):
        read_dense(path)
    path.write_text(json.dumps([{"image_id": 1, "round_id": 1, "gt_relevance": [True] * NUM_OPTIONS}]))
    with pytest.raises(VisDialFormatError, match="bad.json: annotation 0 .*numbers in 0..1"):
        read_dense(path)
