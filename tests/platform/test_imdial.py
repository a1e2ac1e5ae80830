import json

import pytest

from ela.platform.imdial import IMDialFormatError, IMDialRecord, QARound, read_split, write_split


def _record(i: int) -> IMDialRecord:
    return IMDialRecord(
        id=f"scene-{i}",
        image=f"images/{i}.png",
        instruction="I am thirsty",
        candidates=[(10, 10, 40, 60), (50, 12, 80, 70)],
        target=(50, 12, 80, 70),
        rounds=[QARound("Do you want the bottle?", "No, the can please.", (10, 10, 40, 60))],
        region_labels=[[(10, 10, 40, 60), (50, 12, 80, 70)], [(50, 12, 80, 70)]],
    )


def test_round_trip(tmp_path):
    records = [_record(0), _record(1)]
    split, back = read_split(write_split(tmp_path / "train.json", "train", records))
    assert split == "train" and back == records


def _bad(tmp_path, mutate):
    path = write_split(tmp_path / "val.json", "val", [_record(0)])
    doc = json.loads(path.read_text())
    mutate(doc["records"][0])
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda r: r.pop("target"), "missing key 'target'"),
        (lambda r: r.update(target=[5, 5, 1, 9]), "target: a box needs x2 > x1"),
        (lambda r: r.update(candidates=[]), "'candidates' must be a non-empty list"),
        (lambda r: r["rounds"][0].pop("answer"), "rounds[0] needs 'question' and 'answer'"),
        (lambda r: r["region_labels"].pop(), "region_labels needs one entry per dialog prefix"),
        (lambda r: r["candidates"].append([1, 2, 3]), "candidates[2]: a box must be"),
        (lambda r: r.update(target=[50, 12, float("inf"), 70]), "target: a box needs finite numbers"),
        (lambda r: r["candidates"][0].__setitem__(0, float("nan")), "candidates[0]: a box needs finite"),
        (lambda r: r.update(target=[11, 10, 40, 60]), "target [11.0, 10.0, 40.0, 60.0] is not one"),
        (lambda r: r.update(image="/etc/shadow"), "'image' '/etc/shadow' is outside the data directory"),
        (lambda r: r.update(image="images/../../secret.png"), "is outside the data directory"),
        (lambda r: r.update(image=".."), "is outside the data directory"),
        (lambda r: r.update(image=3), "'image' must be a non-empty path string, got 3"),
        (lambda r: r.update(id=3), "'id' must be a non-empty string"),
        (lambda r: r["rounds"][0].update(answer=["no"]), "rounds[0]: 'question' and 'answer' must be"),
        (lambda r: r.update(rounds={"question": "q"}), "'rounds' must be a list, got dict"),
        (lambda r: r["region_labels"].__setitem__(1, 5), "region_labels[1] must be a list of boxes"),
    ],
)
def test_malformed_record_names_file_record_and_field(tmp_path, mutate, expected):
    path = _bad(tmp_path, mutate)
    with pytest.raises(IMDialFormatError) as err:
        read_split(path)
    assert str(path) in str(err.value) and "record 0" in str(err.value) and expected in str(err.value)


def test_unknown_split_and_duplicate_ids(tmp_path):
    path = tmp_path / "x.json"
    path.write_text(json.dumps({"split": "test", "records": []}))
    with pytest.raises(IMDialFormatError, match="test-seen"):
        read_split(path)
    write_split(path, "test-seen", [_record(3), _record(3)])
    with pytest.raises(IMDialFormatError, match="'scene-3' appears more than once"):
        read_split(path)


def test_an_image_inside_the_data_directory_and_a_file_that_is_not_utf8(tmp_path):
    record = _record(0)
    record.image = "images/./sub/../0.png"  # stays inside: accepted as written
    assert read_split(write_split(tmp_path / "val.json", "val", [record]))[1][0].image == record.image
    path = tmp_path / "latin1.json"
    path.write_bytes('{"split": "val", "records": [], "note": "caf\u00e9"}'.encode("latin-1"))
    with pytest.raises(IMDialFormatError, match=r"latin1.json: not UTF-8 text \(byte 44"):
        read_split(path)
