"""What the drivers' MLflow runs hold for comparing them, against the real sqlite store and without Ray
(``connect`` is stubbed, the stages' work too): a stage's params, its per-epoch loss as a curve, the
checkpoints it wrote as artifacts; the CLIP-RT variants' differing params found with ``search_runs``;
GST's and PROGrasp's stage runs with their roles, iterations, silver counts and modules."""

from __future__ import annotations

import types
from dataclasses import dataclass, replace
from pathlib import Path

import mlflow
import pandas as pd
import pytest
from mlflow.tracking import MlflowClient

from ela.orchestration.job import JobConfig, StagedJob
from ela.platform.tracking import COMMIT_TAG, PARENT_TAG, tracking_uri

HISTORY = [{"epoch": 1, "loss": 0.9}, {"epoch": 2, "loss": 0.5}, {"epoch": 3, "loss": 0.25}]


@pytest.fixture
def no_ray(ela_home: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A staged job without Ray: the stages below never submit work."""
    monkeypatch.setattr("ela.orchestration.job.connect", lambda **kwargs: None)
    monkeypatch.setenv("ELA_GIT_COMMIT", "feedbeef")
    return ela_home


def _client() -> MlflowClient:
    return MlflowClient(tracking_uri=tracking_uri())


def _children(job: StagedJob, parent: str | None = None) -> dict:
    """The runs nested directly under ``parent`` (default: the job's run), by run name."""
    runs = _client().search_runs(
        [job.tracker.experiment_id], f"tags.`{PARENT_TAG}` = '{parent or job.tracker.run_id}'"
    )
    return {r.info.run_name: r for r in runs}


def _artifacts(run_id: str, path: str = "checkpoints") -> list[str]:
    return sorted(a.path for a in _client().list_artifacts(run_id, path))


def _losses(run_id: str, key: str = "train/loss") -> list[tuple[int, float]]:
    return [(m.step, m.value) for m in _client().get_metric_history(run_id, key)]


# ---------------------------------------------------------------- the base


@dataclass
class CurveConfig(JobConfig):
    experiment: str = "curves"
    telemetry: bool = False


class CurveJob(StagedJob):
    name = "curves"

    def write(self, name: str, size: int) -> str:
        path = self.store.path("checkpoints", name)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_bytes(b"w" * size)
        return path

    def stages(self) -> dict:
        pretrain = self.stage(
            "pretrain", lambda: {"checkpoint": self.write("pretrain.pt", 64), "history": HISTORY}
        )
        # a stage that hands on an earlier stage's checkpoint (CLIP-RT-Zero) does not copy it again
        self.stage(
            "zero", lambda: {"checkpoint": pretrain["checkpoint"], "accuracy": 0.5}, {"variant": "zero"}
        )
        self.stage("train", self.train, {"seed": 3})
        self.stage("outside", lambda: {"checkpoint": str(Path(self.store.root).parent / "elsewhere.pt")})
        return {}

    def train(self) -> dict:
        """Two modules in nested runs, as PROGrasp's train stage logs them; the second is too large."""
        self.log_run("vg", {"final_loss": 0.25, "history": HISTORY, "checkpoint": self.write("vg.pt", 64)},
                     {"module": "vg", "epochs": 3})  # fmt: skip
        big = self.write("aint.pt", 2 * 2**20)
        self.log_run("aint", {"final_loss": 0.5, "checkpoint": big}, {"module": "aint"})
        return {"modules": 2}


def test_a_stage_run_holds_its_params_curves_and_the_checkpoints_it_wrote(no_ray: Path) -> None:
    with CurveJob(CurveConfig(checkpoint_artifacts_mb=1)) as job:
        job.run()
    runs = _children(job)
    assert set(runs) == {"pretrain", "zero", "train", "outside"}
    pretrain = runs["pretrain"].info.run_id
    assert _losses(pretrain) == [(1, 0.9), (2, 0.5), (3, 0.25)]
    assert _artifacts(pretrain) == ["checkpoints/pretrain.pt"]
    assert "history" not in job.state["pretrain"]  # curves go to MLflow, not to state.json
    assert runs["zero"].data.params == {"variant": "zero"} and _artifacts(runs["zero"].info.run_id) == []
    assert _artifacts(runs["outside"].info.run_id) == []  # only files in the run directory
    assert runs["train"].data.params == {"seed": "3"}
    modules = _children(job, runs["train"].info.run_id)
    vg, aint = modules["vg"].info.run_id, modules["aint"].info.run_id
    assert modules["vg"].data.params == {"module": "vg", "epochs": "3"}
    assert _losses(vg) == [(1, 0.9), (2, 0.5), (3, 0.25)] and modules["vg"].data.metrics["final_loss"] == 0.25
    assert _artifacts(vg) == ["checkpoints/vg.pt"]
    assert _artifacts(aint) == []  # 2 MB > checkpoint_artifacts_mb=1: left in the run directory only
    for run in (*runs.values(), *modules.values(), _client().get_run(job.tracker.run_id)):
        assert run.data.tags[COMMIT_TAG] == "feedbeef"


def test_checkpoint_artifacts_mb_0_copies_none(no_ray: Path) -> None:
    with CurveJob(CurveConfig(checkpoint_artifacts_mb=0)) as job:
        job.run()
    runs = _children(job)
    assert _artifacts(runs["pretrain"].info.run_id) == []
    assert _losses(runs["pretrain"].info.run_id) == [(1, 0.9), (2, 0.5), (3, 0.25)]


# ---------------------------------------------------------------- CLIP-RT


def test_search_runs_finds_what_sets_the_cliprt_variants_apart(no_ray: Path, monkeypatch) -> None:
    from ela.orchestration.cliprt.config import VARIANTS, parse
    from ela.orchestration.cliprt.study import CliprtStudy

    def pretrain_model(self, action_text: str, name: str, k: int = 0) -> dict:
        path = self.store.path("checkpoints", f"{self.tag(k)}{name}.pt")
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_bytes(b"p")
        return {"checkpoint": path, "history": HISTORY}

    def variant(self, name: str, demos: dict, std: dict, pretrained: dict, k: int = 0) -> dict:
        return {"checkpoint": pretrained["pretrain"]["checkpoint"], "success/common": 0.5}

    monkeypatch.setattr(CliprtStudy, "pretrain_model", pretrain_model)
    monkeypatch.setattr(CliprtStudy, "variant", variant)
    cfg = parse(["telemetry=false"])
    with CliprtStudy(cfg) as study:
        study.train_and_evaluate(0, {}, {})
    parent = study.tracker.run_id  # as the MLflow UI's compare view reads them: one row per run
    runs = mlflow.search_runs([study.tracker.experiment_id], f"tags.`{PARENT_TAG}` = '{parent}'")
    variants = runs[runs["params.variant"].notna()].set_index("params.variant")
    assert sorted(variants.index) == sorted(VARIANTS)
    params = variants[[c for c in variants.columns if c.startswith("params.")]]
    differing = [c for c in params.columns if params[c].fillna("-").nunique() > 1]
    expected = [
        "kind",
        "action_text",
        "finetune",
        "std",
        "language_supervision",
        "pretrain_stage",
        "train.loop",
    ]
    assert {f"params.{k}" for k in expected} <= set(differing)
    row = params.loc["cliprt_passive"]
    assert (row["params.std"], row["params.finetune"], row["params.kind"]) == ("False", "True", "cliprt")
    assert row["params.label"] == "CLIP-RT-Passive" and row["params.train.loop"] == "learner"
    assert params.loc["cliprt_action", "params.language_supervision"] == "False"
    assert params.loc["cliprt_action", "params.pretrain_stage"] == "pretrain_action"
    assert (
        params.loc["bc", "params.train.loop"] == "bc"
        and params.loc["cliprt_zero", "params.train.loop"] == "none"
    )
    assert pd.isna(params.loc["cliprt_zero", "params.train.epochs"])  # no finetuning: no loop settings
    assert params.loc["cliprt", "params.train.epochs"] == str(cfg.learner.epochs)
    pretrain = runs[runs["tags.mlflow.runName"] == "pretrain"].iloc[0]
    assert pretrain["params.action_text"] == "language" and pretrain["params.seed"] == str(cfg.seed)
    assert _losses(pretrain["run_id"]) == [(1, 0.9), (2, 0.5), (3, 0.25)]
    assert _artifacts(pretrain["run_id"]) == ["checkpoints/pretrain.pt"]
    assert (runs["tags.mlflow.source.git.commit"] == "feedbeef").all()


# ---------------------------------------------------------------- GST


def test_gst_stage_runs_carry_role_iteration_silver_counts_and_curves(no_ray: Path, monkeypatch) -> None:
    from ela.orchestration.gst.config import parse
    from ela.orchestration.gst.stages import GSTJob

    def train(self, role: str, name: str, k: int = 0, silver_stages: tuple = (), init: str = "") -> dict:
        path = self.store.path("checkpoints", f"{name}.pt")
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_bytes(b"m")
        return {"loss": 0.25, "history": HISTORY, "checkpoint": path, "silver_stages": len(silver_stages)}

    fleet = lambda self, *a, **kw: types.SimpleNamespace(results={}, restarts=0)  # noqa: E731
    monkeypatch.setattr(GSTJob, "train", train)
    monkeypatch.setattr(GSTJob, "fleet", fleet)
    monkeypatch.setattr(GSTJob, "evaluate", lambda self, checkpoint, name, other_image=False: {"ndcg": 0.5})
    for method in ("offline_check", "samples", "judge"):
        monkeypatch.setattr(GSTJob, method, lambda self, *a, **kw: {})
    cfg = parse(
        ["telemetry=false", "iterations=2", "robustness=false", "tau=40", "tau_keep=0", "shard_size=25"]
    )
    with GSTJob(cfg) as job:
        job.store.write_json("iir.json", [{"image_id": i, "caption": "c"} for i in range(30)])
        job.models(0)
    top = _children(job)
    teacher = top["teacher"]
    assert teacher.data.params["role"] == "teacher" and teacher.data.params["iteration"] == "0"
    assert _losses(teacher.info.run_id) == [(1, 0.9), (2, 0.5), (3, 0.25)]
    assert _artifacts(teacher.info.run_id) == ["checkpoints/teacher.pt"]
    assert top["questioner"].data.params["role"] == "questioner"
    assert top["iter2"].data.params == {"iteration": "2", "teacher": "student-iter1"}
    steps = _children(job, top["iter2"].info.run_id)
    student = steps["student"].data.params
    assert (student["role"], student["iteration"], student["tau"], student["ppl"]) == (
        "student",
        "2",
        "40.0",
        "True",
    )
    assert student["silver_dialogs"] == "60"  # 30 images in each of the two iterations so far
    assert student["silver_rounds_kept"] == "0"  # the stubbed generators wrote no rounds
    assert steps["generate"].data.params["images"] == "30" and steps["generate"].data.params["shards"] == "2"
    assert steps["filter"].data.params == {"iteration": "2", "ppl": "True", "tau": "40.0", "tau_keep": "0.0"}
    assert steps["evaluate"].data.params == {"iteration": "2", "model": "student-iter2"}
    assert _losses(steps["student"].info.run_id) == [(1, 0.9), (2, 0.5), (3, 0.25)]
    assert _artifacts(steps["student"].info.run_id) == ["checkpoints/student-iter2.pt"]


# ---------------------------------------------------------------- PROGrasp


def test_prograsp_module_runs_carry_their_params_curves_and_checkpoints(no_ray: Path, monkeypatch) -> None:
    from ela.orchestration.prograsp import stages
    from ela.orchestration.prograsp.config import parse

    def remote(module, cfg, split, features, clip, out_path, *bus) -> dict:  # bus: hub, run id, name
        Path(out_path).parent.mkdir(parents=True, exist_ok=True)
        Path(out_path).write_bytes(b"m")
        epochs = {"vg": cfg.vg_epochs, "qgen": cfg.dialog_epochs, "aint": cfg.aint_epochs}[module]
        history = [{"epoch": e, "loss": 1.0 / e} for e in range(1, epochs + 1)]
        return {"examples": 8, "final_loss": 1.0 / epochs, "history": history, "vocab": 9, "seconds": 0.1}

    task = types.SimpleNamespace(options=lambda **kw: types.SimpleNamespace(remote=remote))
    monkeypatch.setattr(stages, "train_module_task", task)
    monkeypatch.setattr(stages, "ray", types.SimpleNamespace(get=lambda value: value))
    cfg = parse(["telemetry=false", "train.vg_epochs=3", "train.dialog_epochs=2", "train.aint_epochs=4"])
    with stages.PrograspJob(cfg) as job:
        job.state["data"] = {"train": "imdial/train.json"}
        job.stage("train", lambda: job.train("clip.pt", 0), {"seed": cfg.seed})
    train = _children(job)["train"]
    modules = _children(job, train.info.run_id)
    assert set(modules) == {"vg", "qgen", "aint"}
    vg, aint = modules["vg"].data.params, modules["aint"].data.params
    assert (vg["module"], vg["epochs"], vg["vg_match"]) == ("vg", "3", "True")
    assert (aint["module"], aint["epochs"], aint["counterfactual"]) == (
        "aint",
        "4",  # the discriminative A-int's own epochs
        str(cfg.train.counterfactual),
    )
    assert (aint["aint_discriminative"], aint["practice_dialogs"], vg["practice_dialogs"]) == (
        "True",
        "6",
        "6",
    )
    assert modules["qgen"].data.params["epochs"] == "2"
    assert _losses(modules["vg"].info.run_id) == [(1, 1.0), (2, 0.5), (3, 1 / 3)]
    for module, run in modules.items():
        assert _artifacts(run.info.run_id) == [f"checkpoints/{module}.pt"]
    assert set(job.state["train"]) == {"vg", "qgen", "aint", "seconds"}  # no curves in state.json


def test_variant_params_follow_the_variant_table() -> None:
    from ela.orchestration.cliprt.config import VARIANTS, CliprtAblationConfig, variant_params

    cfg = CliprtAblationConfig()
    for name, spec in VARIANTS.items():
        params = variant_params(name, cfg, k=1)
        assert params["variant"] == name and params["std"] == spec.std and params["finetune"] == spec.finetune
        assert params["seed"] == 1  # the job's seed 0 + training seed index 1
    bc = variant_params("bc", replace(cfg, bc=replace(cfg.bc, epochs=7)))
    assert bc["train.epochs"] == 7 and bc["train.loop"] == "bc"
