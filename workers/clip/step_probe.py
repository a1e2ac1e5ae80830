"""The CLIP-RT step probe: can a linear layer on frozen CLIP image features name the next action?

Scripted CLIP-RT demonstrations (workers/cliprt/collect.py ``scripted_episode``, the rule translator)
of ``StepProbeConfig.tasks`` are rendered once at the study's image size and cached in a run store
keyed by the config's rendering fields (``<ELA_HOME>/runs/clip-steps-<hash>/steps/shard-*.npz``:
``images`` [T, S, S, 3] uint8, ``action_ids`` [T] (the nearest vocabulary action, the CLIP-RT
label), ``episodes`` [T] and ``meta``, one JSON record per episode). ``step_probe`` fits a linear
probe (models/clip/probes.py) on the steps of most episodes and scores it on whole held-out ones,
against always answering the most frequent training action.
"""

from __future__ import annotations

import io
import json
from dataclasses import asdict, dataclass

import numpy as np
import ray
import torch

from ela.models.clip.model import config_hash
from ela.models.clip.probes import linear_probe
from ela.platform.checks import at_least, between, non_empty
from ela.platform.store import RunStore
from ela.sim.world.scene_spec import OBSERVATION_CAMERAS
from ela.workers.features import clip_image_features

STAGE = "steps"  # the run-store stage of the step shards
STEP_SEED_OFFSET = 3_000_000  # episode seeds apart from the pairs' scenes and CLIP-RT's collection
TASK_STRIDE = 1000  # seeds per task: episodes per task must stay below it


@dataclass
class StepProbeConfig:
    tasks: list[str] = non_empty(factory=lambda: ["pick_up"])  # names in ela.sim.tasks.TASKS
    # scripted episodes per task (about 12 steps each for pick_up); 0 = no step probe
    episodes: int = at_least(0, default=120)
    image_size: int = at_least(16, default=96)  # px, square: the CLIP-RT study's (cliprt/conf/default.yaml)
    # the frames' camera, the CLIP-RT study's (sim/world/scene_spec.py OBSERVATION_CAMERAS)
    camera: str = "wrist"
    # fraction of each task's EPISODES whose steps form the test set
    heldout: float = between(0, 1, low_open=True, high_open=True, default=0.2)
    episodes_per_shard: int = at_least(1, default=20)  # episodes rendered by one Ray task (one shard)
    seed: int = 0  # episode e of task t: STEP_SEED_OFFSET + seed * 100_000 + 1000 * t's TASKS position + e

    def __post_init__(self):
        if self.camera not in OBSERVATION_CAMERAS:
            raise ValueError(
                f"StepProbeConfig.camera={self.camera!r}: expected one of {', '.join(OBSERVATION_CAMERAS)}"
            )
        if self.episodes >= TASK_STRIDE:  # episode seeds of one task must not reach the next task's
            raise ValueError(f"StepProbeConfig.episodes={self.episodes!r}: expected < {TASK_STRIDE}")


def steps_run_id(cfg: StepProbeConfig) -> str:
    """The run-store id that caches the steps of ``cfg`` (its rendering fields only: ``heldout``
    chooses among the same episodes)."""
    render = {k: v for k, v in asdict(cfg).items() if k != "heldout"}
    return f"clip-steps-{config_hash(render)}"


def episode_list(cfg: StepProbeConfig) -> list[tuple[str, int]]:
    """Every (task, episode) of ``cfg``, task-major: global episode i is entry i."""
    return [(task, e) for task in cfg.tasks for e in range(cfg.episodes)]


def n_step_shards(cfg: StepProbeConfig) -> int:
    """How many shards the steps of ``cfg`` fill (0 when it has no episodes)."""
    return -(-len(episode_list(cfg)) // cfg.episodes_per_shard)


def episode_seed(cfg: StepProbeConfig, task: str, episode: int) -> int:
    """The reset seed of ``episode`` of ``task``."""
    from ela.sim.tasks import TASKS

    return STEP_SEED_OFFSET + cfg.seed * 100_000 + TASK_STRIDE * list(TASKS).index(task) + episode


def render_step_shard(cfg: StepProbeConfig, shard: int) -> bytes:
    """The ``.npz`` bytes of shard ``shard``: its episodes played by the scripted teleoperator."""
    from ela.sim.cliprt.llm_translate import make_translator
    from ela.sim.env import TabletopEnv
    from ela.workers.cliprt.collect import scripted_episode

    translator = make_translator("rules")
    episodes = episode_list(cfg)
    first = shard * cfg.episodes_per_shard
    images, actions, owners, meta, envs = [], [], [], [], {}
    try:
        for gid in range(first, min(len(episodes), first + cfg.episodes_per_shard)):
            task, e = episodes[gid]
            if task not in envs:
                envs[task] = TabletopEnv(task=task, image_size=cfg.image_size, camera=cfg.camera)
            seed = episode_seed(cfg, task, e)
            episode = scripted_episode(envs[task], translator, seed)
            images += [s.image for s in episode.steps]
            actions += [s.action_id for s in episode.steps]
            owners += [gid] * len(episode.steps)
            meta.append(
                {
                    "episode": gid,
                    "task": task,
                    "seed": seed,
                    "steps": len(episode.steps),
                    "success": episode.success,
                }
            )
    finally:
        for env in envs.values():
            env.close()
    side = cfg.image_size
    buf = io.BytesIO()
    np.savez(
        buf,
        images=np.stack(images).astype(np.uint8) if images else np.zeros((0, side, side, 3), np.uint8),
        action_ids=np.array(actions, np.int64),
        episodes=np.array(owners, np.int64),
        meta=np.array(json.dumps(meta)),
    )
    return buf.getvalue()


def write_step_shard(cfg: StepProbeConfig, shard: int, home: str | None = None) -> str:
    """Render shard ``shard`` into the step store once; returns its path (a done shard is skipped)."""
    store = RunStore(steps_run_id(cfg), home)
    if store.is_done(STAGE, shard):
        return store.shard_path(STAGE, shard, "npz")
    return store.write_shard(STAGE, shard, render_step_shard(cfg, shard), "npz")


def ensure_steps(
    cfg: StepProbeConfig, home: str | None = None, max_in_flight: int = 2, use_ray: bool | None = None
) -> int:
    """Render every missing step shard of ``cfg``; returns the number of steps in the store.

    ``use_ray``: render as Ray tasks (at most ``max_in_flight`` at once), or one shard after another in
    this process; None = Ray tasks when Ray is initialized. A Ray actor that holds all the CPUs (the
    pretraining Learner) passes False: tasks it submitted would wait for CPUs it never frees.
    """
    from ela.platform.home import ela_home
    from ela.sim.tasks import TASKS

    unknown = [t for t in cfg.tasks if t not in TASKS]
    if unknown:
        raise KeyError(f"StepProbeConfig.tasks: unknown {unknown}; known tasks: {', '.join(TASKS)}")
    home = home or str(ela_home())
    store = RunStore(steps_run_id(cfg), home)
    todo = [i for i in range(n_step_shards(cfg)) if not store.is_done(STAGE, i)]
    if todo:
        store.write_json("config.json", asdict(cfg))
    if use_ray is None:
        use_ray = ray.is_initialized()
    if use_ray and todo:
        task = ray.remote(num_cpus=1, max_retries=2)(write_step_shard)
        in_flight: list = []
        for index in todo:
            if len(in_flight) >= max_in_flight:
                ready, in_flight = ray.wait(in_flight, num_returns=1)
                ray.get(ready)  # a failed task raises here, naming its error
            in_flight.append(task.remote(cfg, index, home))
        ray.get(in_flight)
    else:
        for index in todo:
            write_step_shard(cfg, index, home)
    return len(load_steps(cfg, home)[1])


def load_steps(
    cfg: StepProbeConfig, home: str | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
    """All rendered steps of ``cfg`` in episode order: (images [T, S, S, 3] uint8, action_ids [T],
    episodes [T] global episode ids, one meta record per episode)."""
    store = RunStore(steps_run_id(cfg), home)
    parts = []
    for index in range(n_step_shards(cfg)):
        with np.load(io.BytesIO(store.read_shard(STAGE, index)), allow_pickle=False) as npz:
            parts.append((npz["images"], npz["action_ids"], npz["episodes"], json.loads(str(npz["meta"]))))
    if not parts:
        side = cfg.image_size
        return np.zeros((0, side, side, 3), np.uint8), np.zeros(0, np.int64), np.zeros(0, np.int64), []
    return (
        np.concatenate([p[0] for p in parts]),
        np.concatenate([p[1] for p in parts]),
        np.concatenate([p[2] for p in parts]),
        [m for p in parts for m in p[3]],
    )


def heldout_episodes(cfg: StepProbeConfig) -> np.ndarray:
    """The global ids of the held-out episodes: ``round(heldout * episodes)`` of each task (at least
    one, and at least one left to train on), drawn with ``seed``."""
    rng = np.random.default_rng(cfg.seed)
    n = min(cfg.episodes - 1, max(1, round(cfg.heldout * cfg.episodes)))
    chosen = [t * cfg.episodes + rng.permutation(cfg.episodes)[:n] for t in range(len(cfg.tasks))]
    return np.sort(np.concatenate(chosen)) if chosen else np.zeros(0, np.int64)


@torch.no_grad()
def step_probe(
    model: torch.nn.Module, cfg: StepProbeConfig, home: str | None = None, batch_size: int = 128
) -> dict:
    """The held-out top-1 step accuracy of a linear probe on ``model``'s frozen image features.

    Renders the steps first if the store lacks them (in this process). Returns ``cliprt_probe_acc``,
    ``cliprt_probe_majority`` (the most frequent training action, scored on the held-out steps),
    ``cliprt_probe_chance`` (1 / actions seen in training) and ``cliprt_probe_n`` (held-out steps);
    ``{}`` when ``cfg.episodes`` < 2 (nothing to hold out) or no step was rendered.
    """
    if cfg.episodes < 2 or not cfg.tasks:
        return {}
    ensure_steps(cfg, home, use_ray=False)
    images, actions, episodes, _ = load_steps(cfg, home)
    test = np.isin(episodes, heldout_episodes(cfg))
    if not len(images) or test.all() or not test.any():
        return {}
    model.eval()
    features = clip_image_features(model, images, batch_size)["global"]
    result = linear_probe(features[~test], actions[~test], features[test], actions[test], seed=cfg.seed)
    return {
        "cliprt_probe_acc": result["acc"],
        "cliprt_probe_majority": result["majority"],
        "cliprt_probe_chance": result["chance"],
        "cliprt_probe_n": result["n"],
    }
