"""The GST job's sweep (``sweep.*``, orchestration/gst/config.py): Table 3.2's ablations and Table 3.3's
low-data regime as arms of the job itself, run after its main path, so that one job writes one findings
report with every row. :class:`SweepStages` is the part of ``GSTJob`` that holds them.

An arm is a *view* of the job: the same store, state, tracker, bus and object-store regions, another
config, and three prefixes that say where its stages and files go and whose it reads (``""``: the main
path's):

    arm          its stages and files: ``ablation/no-ppl/iter1/student``, ``checkpoints/regime/teacher.pt``
    models_arm   the gold training dialogs, baselines, teacher and questioner it starts from
    silver_arm   the retrieved images and the iteration-1 silver it reads

================  ===============  ==========  ==========  =========================================
arm               arm              models_arm  silver_arm  what it runs
================  ===============  ==========  ==========  =========================================
no-ppl            ablation/no-ppl/ ""          ""          filter (keeps all), student, evaluation
no-mcr            ablation/no-mcr/ ""          ""          filter, student without MCR, evaluation
no-iir            ablation/no-iir/ ""          its own     random images, silver, filter, student, ...
regime (0.1)      regime/          its own     its own     gold prefix, baselines, teacher, ... iter1
================  ===============  ==========  ==========  =========================================

Each ablation arm starts from the main path's teacher and questioner with the main path's seeds, so it
differs from iteration 1 only in the part it removes, and its student pairs with ``student-iter1`` on
the same validation rounds. With ``tau_keep`` the no-iir arm fits τ on its own silver by the same rule
(the share kept), as a job run with ``iir.enabled=false`` would. The regime arm keeps the first share of
the job's own gold dialogs (the same dialogs, fewer of them) and the job's vocabulary. Every arm runs one
iteration, no attacks and one training seed: with ``seeds=N`` its rows pair with the main path's first.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any, Self

from ela.orchestration.gst.config import SweepConfig
from ela.orchestration.gst.findings import FindingsConfig
from ela.orchestration.gst.iteration import metric_view, seed_prefix


class SweepStages:
    """The sweep's arms of a ``GSTJob`` (module docstring); the main path's prefixes are all empty."""

    arm = ""  # the prefix of the stages and files this view makes
    models_arm = ""  # the prefix of the gold training dialogs, baselines, teacher and questioner it uses
    silver_arm = ""  # the prefix of the retrieval and iteration-1 silver it reads
    parent_gold_fraction = 1.0  # a view's: the main path's gold_fraction

    def prefix(self, k: int = 0) -> str:
        """Stage and file prefix of training seed index ``k`` in this view."""
        return self.arm + seed_prefix(k)

    def model_prefix(self, k: int = 0) -> str:
        return self.models_arm + seed_prefix(k)

    def silver_prefix(self, k: int = 0) -> str:
        return self.silver_arm + seed_prefix(k)

    @property
    def retrieval_file(self) -> str:
        """The run file of the images IIR (or the random draw) chose for this view's silver."""
        return f"{self.silver_arm}iir.json"

    @property
    def baseline_units(self) -> str:
        """The reference rankings' per-round units of this view's gold (val and test)."""
        return f"eval/{self.models_arm}baselines.json"

    def view(self, key: str) -> Self:
        """The arm ``key`` (one of ``sweep.arms``, or ``regime``) as a view of this job."""
        cfg = dataclasses.replace(self.cfg, iterations=1, robustness=False, seeds=1, sweep=SweepConfig(),
                                  findings=FindingsConfig(resamples=self.cfg.findings.resamples))  # fmt: skip
        arm = f"ablation/{key}/" if key != "regime" else "regime/"
        models, silver = "", ""
        if key == "no-ppl":
            cfg = dataclasses.replace(cfg, ppl=False)
        elif key == "no-mcr":
            cfg = dataclasses.replace(cfg, dialog=dataclasses.replace(cfg.dialog, mcr=False))
        elif key == "no-iir":
            cfg, silver = dataclasses.replace(cfg, iir=dataclasses.replace(cfg.iir, enabled=False)), arm
        elif key == "regime":
            cfg, models, silver = (
                dataclasses.replace(cfg, gold_fraction=self.cfg.sweep.gold_fraction),
                arm,
                arm,
            )
        else:
            raise ValueError(f"sweep: no arm {key!r}")
        out = copy.copy(self)  # shares the store, state, tracker, bus and regions; the config is its own
        out.cfg, out.arm, out.models_arm, out.silver_arm = cfg, arm, models, silver
        out.parent_gold_fraction = self.cfg.gold_fraction
        return out

    def sweep_keys(self) -> list[str]:
        """The arms this job runs, in order: ``sweep.arms``, then ``regime`` when sweep.gold_fraction > 0."""
        return [*self.cfg.sweep.arms, *(["regime"] if self.cfg.sweep.gold_fraction else [])]

    def run_sweep(self) -> None:
        """Each arm as one stage (``ablation/<key>``, ``regime``) whose stages nest under it."""
        self.regions  # noqa: B018  (put before the views are made, so that they share its object-store copy)
        for key in self.sweep_keys():
            view = self.view(key)
            body = view.low_data if key == "regime" else view.ablation
            self.stage(view.arm.rstrip("/"), body, {"arm": key, **view.arm_params()})

    def arm_params(self) -> dict[str, Any]:
        """The arm stage's MLflow params: the switches and the gold share its config has."""
        cfg = self.cfg
        return {
            "ppl": cfg.ppl,
            "mcr": cfg.dialog.mcr,
            "iir": cfg.iir.enabled,
            "gold_fraction": cfg.gold_fraction,
        }

    def ablation(self) -> dict:
        """One ablation arm: its own retrieval where it draws images at random, then iteration 1 from
        the main path's teacher."""
        if self.silver_arm:
            self.stage(f"{self.arm}iir", lambda: self.retrieve(len(self.gold("train"))))
        teacher = self.state[f"{self.model_prefix()}teacher"]["checkpoint"]
        return self.iteration(1, teacher)

    def low_data(self) -> dict:
        """The low-data arm: the first share of the job's gold training dialogs, its baselines and
        retrieval, then teacher, questioner and iteration 1 (``models``)."""
        self.stage(f"{self.arm}gold", self.write_regime_gold)
        self.stage(f"{self.arm}baselines", self.score_baselines)
        self.stage(f"{self.arm}iir", lambda: self.retrieve(len(self.gold("train"))))
        return metric_view(self.models(0)["student-iter1"])

    def write_regime_gold(self) -> dict:
        """The regime's gold training dialogs: the first ``sweep.gold_fraction / gold_fraction`` of the
        job's (at least 2), written where this view's ``gold("train")`` reads them."""
        from ela.platform.visdial import read_dialogs, write_dialogs

        dialogs = read_dialogs(self.store.path("gold", "train.json"))
        share = self.cfg.gold_fraction / self.parent_gold_fraction
        keep = max(2, round(share * len(dialogs)))
        write_dialogs(self.gold_path("train"), dialogs[:keep], split="train")
        return {"n_train": keep, "of": len(dialogs), "gold_fraction": self.cfg.gold_fraction}

    def gold_path(self, split: str) -> str:
        """Where this view's gold ``split`` lies: the training dialogs are the view's own."""
        arm = self.models_arm if split == "train" else ""
        return self.store.path("gold", f"{arm}{split}.json")

    def sweep_results(self) -> dict[str, dict]:
        """Each arm's results in the layout of ``report/units.json`` (orchestration/gst/findings.py)."""
        out = {}
        for key in self.sweep_keys():
            view = self.view(key)
            out[key] = {"config": view.run_config(), "seeds": [view.seed_results(0)]}
        return out
