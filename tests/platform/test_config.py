"""ela.platform.config: structured configs, presets, overrides and the errors that name the key."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import pytest
import yaml
from omegaconf import MISSING, OmegaConf

from ela.platform.checks import (
    RANGE,
    Range,
    above,
    at_least,
    between,
    fraction,
    non_empty,
    probability,
    validate,
)
from ela.platform.config import (
    COMMAND_LINE,
    ConfigError,
    flatten,
    list_presets,
    load_config,
    preset_path,
    to_dict,
    to_yaml,
)


class Sampler(Enum):
    TOPK = "topk"
    GREEDY = "greedy"


@dataclass
class ModelConfig:
    name: str = "tiny-clip"  # model config name
    width: int = 64  # embedding width
    dropout: float = 0.1  # dropout probability


@dataclass
class DataConfig:
    path: str = MISSING  # required: where the data live
    image_size: int = 64  # pixels


@dataclass
class RootConfig:
    iters: int = 2  # GST iterations
    tau: float = 50.0  # perplexity threshold
    flag: bool = False  # any switch
    sampler: Sampler = Sampler.TOPK  # decoding
    seeds: list[int] = field(default_factory=lambda: [0, 1])  # seeds to run
    tags: list[str] = field(default_factory=list)  # free tags
    limit: int | None = None  # optional cap
    model: ModelConfig = field(default_factory=ModelConfig)  # nested
    data: DataConfig = field(default_factory=DataConfig)  # nested with a required field
    teacher: ModelConfig | None = None  # optional nested
    heads: list[ModelConfig] = field(default_factory=list)  # list of nested
    weights: dict[str, float] = field(default_factory=dict)  # open mapping


OK = ["data.path=/data"]  # satisfies the one required field


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# ---- merging -----------------------------------------------------------------------------------


def test_defaults_give_a_real_dataclass_instance():
    cfg = load_config(RootConfig, overrides=OK)
    assert type(cfg) is RootConfig and type(cfg.model) is ModelConfig
    assert cfg == RootConfig(data=DataConfig(path="/data"))


def test_overrides_parse_values_as_yaml():
    cfg = load_config(
        RootConfig,
        overrides=[
            *OK,
            "iters=3",
            "tau=1e-3",
            "flag=true",
            "model.name=ViT-B-32",
            "seeds=[3, 4, 5]",
            "limit=10",
            "sampler=GREEDY",
            "weights.mcr=0.5",
        ],
    )
    assert cfg.iters == 3 and cfg.tau == pytest.approx(1e-3) and cfg.flag is True
    assert cfg.model == ModelConfig(name="ViT-B-32")
    assert cfg.seeds == [3, 4, 5] and cfg.limit == 10
    assert cfg.sampler is Sampler.GREEDY
    assert cfg.weights == {"mcr": 0.5}
    assert load_config(RootConfig, overrides=[*OK, "limit=null"]).limit is None
    assert load_config(RootConfig, overrides=[*OK, "model.name="]).model.name == ""
    assert load_config(RootConfig, overrides=[*OK, "teacher.width=5"]).teacher == ModelConfig(width=5)


def test_preset_then_overrides_take_precedence(tmp_path):
    preset = write(
        tmp_path / "smoke.yaml", "iters: 5\nmodel:\n  width: 32\n  name: from-preset\ndata:\n  path: /p\n"
    )
    cfg = load_config(RootConfig, preset, ["model.name=from-cli"])
    assert cfg.iters == 5  # preset over default
    assert cfg.model == ModelConfig(name="from-cli", width=32, dropout=0.1)  # cli over preset; rest kept
    assert cfg.data.path == "/p"
    assert load_config(RootConfig, str(preset)).iters == 5  # a str path works too
    assert load_config(RootConfig, {"iters": 7, "data": {"path": "x"}}).iters == 7  # and a dict


def test_optional_nested_list_of_nested_and_enum_by_value_in_preset(tmp_path):
    preset = write(
        tmp_path / "p.yaml",
        "teacher: {width: 8}\nheads:\n  - {name: a}\n  - {width: 3}\nsampler: GREEDY\ndata: {path: d}\n",
    )
    cfg = load_config(RootConfig, preset, ["heads.1.dropout=0.5"])
    assert cfg.teacher == ModelConfig(width=8)
    assert cfg.heads == [ModelConfig(name="a"), ModelConfig(width=3, dropout=0.5)]
    assert cfg.sampler is Sampler.GREEDY


def test_instance_as_schema_gives_its_values_as_defaults():
    base = RootConfig(iters=9, data=DataConfig(path="/base"))
    cfg = load_config(base, overrides=["tau=1.5"])
    assert (cfg.iters, cfg.tau, cfg.data.path) == (9, 1.5, "/base")
    assert base.tau == 50.0  # the instance itself is untouched


def test_empty_preset_file_is_no_change(tmp_path):
    assert load_config(RootConfig, write(tmp_path / "e.yaml", ""), OK) == load_config(RootConfig, None, OK)


# ---- errors name key, value, expected type and source -----------------------------------------


def error(*args, **kwargs) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_config(*args, **kwargs)
    return info.value


def test_unknown_key_lists_the_known_keys_at_that_level(tmp_path):
    e = error(RootConfig, overrides=[*OK, "model.widht=3"])
    assert e.key == "model.widht" and e.source == COMMAND_LINE
    msg = str(e)
    assert "unknown key 'model.widht'" in msg and "3" in msg and COMMAND_LINE in msg
    assert "name, width, dropout" in msg

    preset = write(tmp_path / "typo.yaml", "itres: 3\n")
    e = error(RootConfig, preset, OK)
    assert e.key == "itres" and "typo.yaml" in str(e) and "iters" in str(e) and "tau" in str(e)


def test_wrong_type_names_key_value_expected_type_and_source(tmp_path):
    e = error(RootConfig, overrides=[*OK, "iters=abc"])
    assert (e.key, e.value, e.expected, e.source) == ("iters", "abc", "int", COMMAND_LINE)
    assert "'iters'" in str(e) and "'abc'" in str(e) and "int" in str(e) and COMMAND_LINE in str(e)

    preset = write(tmp_path / "bad.yaml", "model:\n  width: wide\ndata: {path: x}\n")
    e = error(RootConfig, preset)
    assert (e.key, e.value, e.expected) == ("model.width", "wide", "int")
    assert "bad.yaml" in str(e)

    e = error(RootConfig, {"heads": [{}, {"width": "q"}]}, OK)
    assert (e.key, e.value, e.source) == ("heads.1.width", "q", "preset (dict)")

    e = error(RootConfig, overrides=[*OK, "sampler=beam"])
    assert e.key == "sampler" and "TOPK" in str(e) and "GREEDY" in str(e) and "'beam'" in str(e)

    e = error(RootConfig, overrides=[*OK, "seeds=3"])
    assert e.key == "seeds" and e.expected == "list[int]"

    e = error(RootConfig, overrides=[*OK, "limit=many"])
    assert e.key == "limit" and e.expected == "int or None"

    e = error(RootConfig, overrides=[*OK, "flag=maybe"])
    assert e.key == "flag" and e.expected == "bool"

    e = error(RootConfig, {"model": 3}, OK)
    assert e.key == "model" and "ModelConfig" in str(e)


def test_sub_key_of_a_scalar_and_bad_list_index():
    e = error(RootConfig, overrides=[*OK, "iters.x=1"])
    assert e.key == "iters.x" and "int" in str(e)
    e = error(RootConfig, overrides=[*OK, "heads.0.width=3"])  # heads is empty
    assert e.key == "heads.0.width" and "0 items" in str(e)
    e = error(RootConfig, overrides=[*OK, "seeds.x=1"])
    assert e.key == "seeds.x" and "list index" in str(e)


def test_missing_required_value_is_an_error_after_merging(tmp_path):
    e = error(RootConfig)
    assert e.key == "data.path" and e.expected == "str"
    assert "missing required value" in str(e) and "data.path=VALUE" in str(e)
    preset = write(tmp_path / "nopath.yaml", "iters: 3\n")
    assert "nopath.yaml" in str(error(RootConfig, preset))
    assert load_config(RootConfig, preset, OK).iters == 3  # set on the command line instead


@pytest.mark.parametrize("item", ["iters", "=3", " =3", ""])
def test_malformed_override(item):
    e = error(RootConfig, overrides=[*OK, item])
    assert "not key=value" in str(e) and repr(item) in str(e) and e.source == COMMAND_LINE


def test_override_value_that_is_not_yaml():
    e = error(RootConfig, overrides=[*OK, "tags=[a, b"])
    assert e.key == "tags" and "not valid YAML" in str(e)


def test_bad_preset_files_are_named(tmp_path):
    missing = tmp_path / "nope.yaml"
    assert "nope.yaml" in str(error(RootConfig, missing)) and "does not exist" in str(
        error(RootConfig, missing)
    )
    broken = write(tmp_path / "broken.yaml", "iters: [1, 2\n")
    assert "broken.yaml" in str(error(RootConfig, broken)) and "not valid YAML" in str(
        error(RootConfig, broken)
    )
    listy = write(tmp_path / "listy.yaml", "- 1\n- 2\n")
    e = error(RootConfig, listy)
    assert "listy.yaml" in str(e) and "mapping" in str(e) and "list" in str(e)


def test_schema_must_be_a_dataclass():
    with pytest.raises(ConfigError, match="not a dataclass"):
        load_config(dict)


def test_bad_input_never_half_applies(tmp_path):
    base = RootConfig(data=DataConfig(path="/b"))
    before = dataclasses.replace(base)
    with pytest.raises(ConfigError):
        load_config(base, {"iters": 4, "tau": "x"})
    with pytest.raises(ConfigError):
        load_config(base, overrides=["iters=4", "nope=1"])
    assert base == before
    assert load_config(base).iters == 2  # nothing leaked into the next call


# ---- output helpers -------------------------------------------------------------------------


def test_to_yaml_round_trips_through_a_preset(tmp_path):
    cfg = load_config(
        RootConfig,
        overrides=[*OK, "iters=4", "sampler=GREEDY", "teacher.width=5", "heads=[{name: h}]", "weights.a=1.5"],
    )
    text = to_yaml(cfg)
    assert "sampler: GREEDY" in text and "path: /data" in text
    assert load_config(RootConfig, write(tmp_path / "round.yaml", text)) == cfg
    assert to_yaml(OmegaConf.structured(cfg)) == text  # a DictConfig gives the same YAML
    assert yaml.safe_load(text) == to_dict(cfg)


def test_to_dict_and_flatten_for_mlflow_params():
    cfg = load_config(RootConfig, overrides=[*OK, "weights.mcr=0.5"])
    d = to_dict(cfg)
    assert d["model"] == {"name": "tiny-clip", "width": 64, "dropout": 0.1} and d["sampler"] == "TOPK"
    flat = flatten(cfg)
    assert flat["model.name"] == "tiny-clip" and flat["data.path"] == "/data"
    assert flat["weights.mcr"] == 0.5 and flat["seeds"] == [0, 1] and flat["teacher"] is None
    assert flat["tags"] == [] and "model" not in flat


# ---- presets in orchestration/conf --------------------------------------------------------------


def test_preset_path_finds_a_preset_and_lists_known_names(tmp_path):
    (tmp_path / "gst").mkdir()
    write(tmp_path / "gst" / "smoke.yaml", "iters: 1\n")
    write(tmp_path / "gst" / "paper.yaml", "iters: 5\n")
    assert preset_path("gst", "smoke", root=tmp_path) == tmp_path / "gst" / "smoke.yaml"
    assert list_presets("gst", root=tmp_path) == ["paper", "smoke"]
    with pytest.raises(ConfigError) as info:
        preset_path("gst", "smok", root=tmp_path)
    assert "'smok'" in str(info.value) and "paper, smoke" in str(info.value)
    with pytest.raises(ConfigError, match="known presets: none"):
        preset_path("cliprt", "smoke", root=tmp_path)
    for bad in ("../gst", "/etc"):
        with pytest.raises(ConfigError, match="plain name"):
            preset_path(bad, "smoke", root=tmp_path)
    with pytest.raises(ConfigError, match="plain name"):
        preset_path("gst", "../smoke", root=tmp_path)


def test_preset_path_default_root_is_the_installed_orchestration_conf():
    import ela.orchestration

    conf = Path(ela.orchestration.__file__).parent / "conf"
    for pipeline in sorted(p.name for p in conf.iterdir() if p.is_dir()) if conf.is_dir() else []:
        for name in list_presets(pipeline):
            assert preset_path(pipeline, name) == conf / pipeline / f"{name}.yaml"
    with pytest.raises(ConfigError, match="no preset 'no-such-preset'"):
        preset_path("gst", "no-such-preset")


@dataclass
class Interpolated:
    name: str = "tiny"  # a model name
    run_name: str = "gst-${name}"  # built from name
    bad: str = "ok"  # may be set to a broken interpolation


def test_interpolations_resolve_once_and_errors_name_the_key():
    assert load_config(Interpolated, overrides=["name=big"]).run_name == "gst-big"
    with pytest.raises(ConfigError) as info:
        load_config(Interpolated, overrides=["bad=${nowhere}"])
    assert info.value.key == "bad" and "cannot be resolved" in str(info.value)


# ---- ranges (platform/checks.py): every value checked by load_config, the error names key and range


@dataclass
class OptimConfig:
    lr: float = above(0, default=1e-3)  # learning rate
    batch_size: int = at_least(1, default=8)  # examples per step
    warmup: float = between(0, 1, high_open=True, default=0.0)  # share of the steps warming up


@dataclass
class RangedConfig:
    iterations: int = at_least(1, default=3)  # at least one
    gold_fraction: float = fraction(default=1.0)  # (0, 1]
    lam: float = probability(default=0.9)  # [0, 1]
    tau: float = 50.0  # no range stated: any finite number
    tasks: list[str] = non_empty(factory=lambda: ["pick_up"])  # at least one task
    epsilons: list[float] = non_empty(above(0), factory=lambda: [0.1])  # each > 0
    optim: OptimConfig = field(default_factory=OptimConfig)
    stages: list[OptimConfig] = field(default_factory=list)  # items are checked as nodes


def test_ranges_keep_configs_plain_dataclasses_and_accept_their_bounds():
    cfg = load_config(RangedConfig, None, ["iterations=1", "gold_fraction=1", "lam=0", "optim.warmup=0.5"])
    assert cfg.iterations == 1 and cfg.gold_fraction == 1.0 and cfg.lam == 0.0 and RangedConfig().tau == 50.0
    assert validate(RangedConfig()) == RangedConfig()  # the defaults are in range
    assert dataclasses.fields(RangedConfig)[0].metadata[RANGE] == Range(low=1)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("iterations=0", "iterations=0: expected an integer >= 1"),
        ("iterations=-3", "iterations=-3: expected an integer >= 1"),
        ("gold_fraction=2", "gold_fraction=2.0: expected a finite number in (0, 1]"),
        ("gold_fraction=0", "gold_fraction=0.0: expected a finite number in (0, 1]"),
        ("lam=5", "lam=5.0: expected a finite number in [0, 1]"),
        ("tau=nan", "tau=nan: expected a finite number"),
        ("tau=-.inf", "tau=-inf: expected a finite number"),
        ("tasks=[]", "tasks=[]: expected a non-empty list"),
        ("epsilons=[]", "epsilons=[]: expected a non-empty list of numbers > 0"),
        ("epsilons=[0.1,-0.2]", "epsilons.1=-0.2: expected a finite number > 0"),
        ("optim.lr=-1", "optim.lr=-1.0: expected a finite number > 0"),
        ("optim.lr=.nan", "optim.lr=nan: expected a finite number > 0"),
        ("optim.batch_size=0", "optim.batch_size=0: expected an integer >= 1"),
        ("optim.warmup=1", "optim.warmup=1.0: expected a finite number in [0, 1)"),
        ("stages=[{batch_size: 0}]", "stages.0.batch_size=0: expected an integer >= 1"),
    ],
)
def test_a_value_out_of_its_range_names_the_dotted_key_the_value_and_the_range(override, message):
    with pytest.raises(ConfigError) as err:
        load_config(RangedConfig, None, [override])
    key = message.split("=", 1)[0]
    assert str(err.value) == message and err.value.key == key and err.value.expected in message


def test_a_preset_value_out_of_range_is_caught_too(tmp_path):
    preset = tmp_path / "p.yaml"
    preset.write_text("optim: {batch_size: -2}\n")
    with pytest.raises(ConfigError, match=r"optim.batch_size=-2: expected an integer >= 1"):
        load_config(RangedConfig, preset)
