"""PROGrasp's online experiment (§4.5.2, Table 4.5) on Ray actors: every method grasps in the same
rebuilt IM-Dial-sim scenes.

An actor loads the trained modules once; a shard is one test-seen scene, run by SilentGrasp,
LiteralGrasp, PROGrasp and the random-proposal baseline in turn (the scene rebuilt for each, the same
seeds for each: the asked candidates, Q-gen's sampling and the simulated user's wording), written as
shard ``index`` of the run store's ``online/episodes`` (or the stage it is given: one per training
seed). A scene marked ``single`` is first reduced to the target as the only
candidate (:func:`ela.workers.prograsp.online.non_ambiguous_entry`): the non-ambiguous group.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import ray
import torch

from ela.platform.checks import at_least, probability
from ela.platform.store import RunStore
from ela.sim.prograsp.grasping import GraspConfig
from ela.sim.prograsp.imdial_sim import read_scenes
from ela.workers.prograsp.evaluator import EvalConfig, PrograspModules
from ela.workers.prograsp.features import ProposalConfig, proposal_features, proposals_of
from ela.workers.prograsp.online import (
    METHODS,
    OnlineConfig,
    bind_modules,
    build_episode_scene,
    non_ambiguous_entry,
    run_online_episode,
)

STAGE = "online/episodes"  # the run store's shards of episode rows


@dataclass
class OnlineEvalConfig:
    """Which online episodes run (Table 4.5)."""

    # test-seen scenes, each grasped by every method (the paper: 100); 0 = none
    episodes: int = at_least(0, default=100)
    # fraction of them reduced to the target as the only candidate (paper: 40%)
    non_ambiguous: float = probability(default=0.4)


class PrograspOnlineEvaluator:
    """Runs online episodes of every method, one scene per shard (see the module docstring)."""

    def __init__(self, store: RunStore, clip_path: str, vg_path: str, qgen_path: str, aint_path: str,
                 cfg: EvalConfig, features: ProposalConfig, online: OnlineConfig,
                 grasp: GraspConfig | None = None, stage: str = STAGE):  # fmt: skip
        torch.set_num_threads(1)
        self.store, self.cfg, self.features, self.online, self.grasp = store, cfg, features, online, grasp
        self.stage = stage  # the run store's stage of this actor's episode shards
        # the modules (open_clip) load before anything renders: see orchestration/prograsp/grasp.run
        self.modules = PrograspModules(clip_path, vg_path, qgen_path, aint_path, cfg)
        self._scenes: tuple[str, dict] | None = None

    def _scene(self, split_path: str, record_id: str) -> dict:
        if self._scenes is None or self._scenes[0] != split_path:
            self._scenes = (split_path, read_scenes(split_path))
        if record_id not in self._scenes[1]:
            raise KeyError(f"{split_path}: no scene entry {record_id!r}")
        return self._scenes[1][record_id]

    def run_scene(
        self, index: int, split_path: str, record_id: str, single: bool, T: int, lam: float
    ) -> dict:
        """Every method's episode on scene ``record_id`` of ``split_path`` (reduced to its target as the
        only candidate when ``single``); a shard already done is left as it is."""
        if self.store.is_done(self.stage, index):
            return {"episodes": 0, "seconds": 0.0}
        start = time.perf_counter()
        meta = self._scene(split_path, record_id)
        if single:
            meta = non_ambiguous_entry(meta, self.online)
        seed = int(np.random.default_rng(list(f"{self.cfg.seed}:{meta['id']}".encode())).integers(2**31))
        boxes, _ = proposals_of(meta)
        feat, rows = None, []
        for method in METHODS:
            scene, arm = build_episode_scene(meta, self.online)
            try:
                if feat is None:  # the same scene every time: one encoding serves every method
                    rgb = scene.render(self.online.camera)[0]
                    feat = proposal_features(self.modules.clip, rgb, boxes, self.features)
                vg, qgen, aint = bind_modules(self.modules, feat, seed)
                row = run_online_episode(meta, method, vg, qgen, aint, T, lam, np.random.default_rng(seed),
                                         config=self.online, grasp_config=self.grasp,
                                         scene=(scene, arm))  # fmt: skip
            finally:
                scene.close()
            rows.append({**row, "index": index, "source": record_id})
        self.store.write_jsonl(self.stage, index, rows)
        return {"episodes": len(rows), "seconds": time.perf_counter() - start}


PrograspOnlineActor = ray.remote(num_cpus=1, max_restarts=1)(PrograspOnlineEvaluator)
