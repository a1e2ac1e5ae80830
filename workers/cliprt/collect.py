"""CLIP-RT data collection (§5.3.3, §5.4.3): language teleoperation into MCAP episodes and a dataset index.

One code path for people and scripts: a supervision text goes through a translator (rules or an LLM)
to a 7-D command, the env executes it and counts the step as the nearest vocabulary action.
``supervise`` is that step; ``ela teleop`` calls it with what a person types, ``Collector`` with what a
task's scripted teleoperator says. ``collect_dataset`` fans (task, episode) shards out over Ray
actors (``run_fleet``), each written exactly once through the run store:

    <run>/mcap/shard-00017.mcap     the episode's telemetry (frames, joint state, actions, supervisions)
    <run>/frames/shard-00017.npz    images [T, H, W, 3] uint8, proprio [T, 13], action_ids [T],
                                    commands [T, 7] float32 (the executed command, ``command_7d``),
                                    timestamps [T] float64 (sim time in s of each observation)
    <run>/episodes/shard-00017.jsonl  the episode's index record (below)
    <run>/dataset.jsonl             all index records in shard order: what ``load_dataset`` reads

An index record: {"episode", "task", "seed", "instruction", "source", "mcap", "npz", "steps",
"success", "camera", "actions": [{"row", "action_id", "supervision", "action_text"}]} (a record
without "camera" is from the front camera, the only one before the key); paths are relative to the
index file's folder. STD (workers/cliprt/std.py) writes records of the same layout, so
``load_dataset`` reads both.
"""

from __future__ import annotations

import io
import json
import os
import random
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import ray

from ela.platform.bus import telemetry_key
from ela.platform.checks import at_least, non_empty
from ela.platform.recorder import McapRecorder
from ela.platform.store import RunStore
from ela.sim.cliprt.actions import command_7d
from ela.sim.cliprt.llm_translate import LLMTranslatorConfig, make_translator
from ela.sim.cliprt.paraphrases import Paraphrases
from ela.sim.env import TabletopEnv
from ela.sim.tasks import TASKS
from ela.workers.fleet import FleetReport, run_fleet

EPISODES, FRAMES, MCAP = "episodes", "frames", "mcap"  # run-store stages
INDEX = "dataset.jsonl"  # the dataset index at the run root


@dataclass
class CollectConfig:
    """Scripted collection of CLIP-RT demonstrations; laptop defaults."""

    tasks: list[str] = non_empty(factory=lambda: list(TASKS))  # names in ela.sim.tasks.TASKS
    episodes: int = at_least(1, default=10)  # episodes per task (§5.4.3 collects 10)
    # base seed; episode e of task t is drawn with seed + 1000 * (t's TASKS position) + e
    seed: int = at_least(0, default=0)
    image_size: int = at_least(1, default=128)  # px, square observations
    camera: str = "front"  # the camera the observations come from (sim/world/scene_spec.py CAMERAS)
    translator: str = "rules"  # "rules" (offline) or "llm" (OpenAI-compatible endpoint, see llm_translate)
    llm: LLMTranslatorConfig = field(default_factory=LLMTranslatorConfig)  # the endpoint when translator=llm
    paraphrase: bool = False  # say a sampled paraphrase of each supervision instead of its canonical text
    actors: int = at_least(1, default=2)  # Ray actors collecting in parallel
    # record every n-th camera frame into the MCAP (0 = none; the npz has all)
    frame_every: int = at_least(0, default=1)


@dataclass
class Step:
    """One supervised step: what was seen before it, what was said, and what the arm was told."""

    image: np.ndarray  # [H, W, 3] uint8, the observation the supervision was given on
    proprio: np.ndarray  # [13] float32, the env's proprioception there (joint rad, TCP m, rpy deg, gripper)
    instruction: str  # the episode's instruction
    supervision: str  # the supervision text as said / typed
    action_id: int  # the nearest vocabulary action of the executed command (the training label)
    action_text: str  # that action's canonical text
    command: list  # the 8 numbers executed: dx, dy, dz m; droll, dpitch, dyaw, dwrist deg; gripper or None
    time_s: float = float(
        "nan"
    )  # sim time (s) of the observation, on the telemetry's clock (never goes back)
    command7: np.ndarray | None = None  # [7] the command in the vocabulary layout, absolute gripper


@dataclass
class Episode:
    """A demonstration: its steps in order and how it ended."""

    task: str
    seed: int
    instruction: str
    steps: list[Step] = field(default_factory=list)
    success: bool = False


def task_seed(cfg: CollectConfig, task: str, episode: int) -> int:
    """The scene seed of ``episode`` of ``task`` (independent of which other tasks are collected)."""
    return cfg.seed + 1000 * list(TASKS).index(task) + episode


def supervise(env: TabletopEnv, translator: Any, text: str, obs: dict) -> tuple[Step, tuple]:
    """Language teleoperation of one step: translate ``text``, execute the command in ``env``.

    obs: the current observation (the step records its image). Returns (the Step, the env's
    (obs, reward, terminated, truncated, info) after it). The supervision is also written to the
    env's recorder (topic .../supervision). Raises ValueError (nothing executed) if the translation
    moves nothing (no arm motion, no gripper change) or is no valid command.
    """
    tr = translator.translate_full(text)
    if tr.is_zero and tr.gripper is None:
        raise ValueError(f"supervision {text!r}: the translator found no arm motion or gripper change in it")
    command = [*tr.command, tr.gripper]  # the wrist rotation before the gripper: the env's 8-number form
    before = np.asarray(obs["proprio"], dtype=np.float32).copy()
    time_s = env.log_time_ns() / 1e9
    out = env.step(command)
    info = out[4]
    step = Step(
        obs["rgb"].copy(),
        before,
        obs["instruction"],
        text,
        int(info["supervision"]),
        str(info["supervision_text"]),
        command,
        time_s,
        command_7d(command, env.arm.gripper_target),
    )
    if env.recorder is not None:
        key = telemetry_key(env.run_id, env.cfg.role, env.worker, "supervision")
        message = {
            "step": env.steps,
            "instruction": step.instruction,
            "supervision": text,
            "action_id": step.action_id,
            "action_text": step.action_text,
            "command": command,
            "proprio_before": before.tolist(),
        }
        env.recorder.write_json(key, message, log_time_ns=env.log_time_ns())
    return step, out


def scripted_episode(
    env: TabletopEnv, translator: Any, seed: int, paraphrases: Paraphrases | None = None
) -> Episode:
    """The task's scripted teleoperator supervises ``env`` from reset(seed) until success or max_steps,
    through ``supervise`` (text -> translator -> command). With ``paraphrases`` it says a paraphrase
    of each action (sampled with ``seed``) instead of the canonical text."""
    rng = random.Random(seed)
    obs, _ = env.reset(seed=seed)
    episode = Episode(env.task.name, seed, obs["instruction"])
    for _ in range(env.max_steps):
        action = env.teleop_action()
        text = paraphrases.sample(action.id, rng) if paraphrases is not None else action.text
        step, (obs, _, terminated, truncated, info) = supervise(env, translator, text, obs)
        episode.steps.append(step)
        if terminated or truncated:
            episode.success = bool(info["success"])
            break
    return episode


def episode_npz(steps: list[Step], image_size: int) -> bytes:
    """The compact training copy of an episode (the module docstring's npz layout)."""
    return frames_npz([(s.image, s.proprio, s.action_id, s.command7, s.time_s) for s in steps], image_size)


def frames_npz(rows: list[tuple], image_size: int) -> bytes:
    """An npz of steps, each ``(image [H, W, 3] uint8, proprio [13], action id, command [7], sim time s)``:
    images [T, H, W, 3], proprio [T, 13] float32, action_ids [T], commands [T, 7] float32, timestamps [T]
    float64. Demonstrations and STD trajectories are stored alike."""
    images, proprio, ids, commands, times = zip(*rows, strict=True) if rows else ([], [], [], [], [])
    buf = io.BytesIO()
    np.savez(
        buf,
        images=np.stack(images) if rows else np.zeros((0, image_size, image_size, 3), np.uint8),
        proprio=np.stack(proprio).astype(np.float32) if rows else np.zeros((0, 13), np.float32),
        action_ids=np.array(ids, np.int64),
        commands=np.stack(commands).astype(np.float32) if rows else np.zeros((0, 7), np.float32),
        timestamps=np.array(times, np.float64),
    )
    return buf.getvalue()


def episode_record(
    episode: Episode, episode_id: int, mcap: str | None, npz: str, source: str, camera: str = "front"
) -> dict:
    """The dataset-index record of ``episode`` (see the module docstring); paths relative to the index;
    ``camera``: the camera its images came from."""
    actions = [
        {"row": i, "action_id": s.action_id, "supervision": s.supervision, "action_text": s.action_text}
        for i, s in enumerate(episode.steps)
    ]
    return {
        "episode": episode_id,
        "task": episode.task,
        "seed": episode.seed,
        "instruction": episode.instruction,
        "source": source,
        "mcap": mcap,
        "npz": npz,
        "steps": len(episode.steps),
        "success": episode.success,
        "camera": camera,
        "actions": actions,
    }


class Collector:
    """Collects scripted episodes into a run store, one shard per (task, episode) pair, exactly once."""

    def __init__(self, store: RunStore, cfg: CollectConfig):
        self.store, self.cfg = store, cfg
        self.translator = make_translator(cfg.translator, llm=cfg.llm)
        self.paraphrases = Paraphrases.load() if cfg.paraphrase else None

    def shard(self, index: int) -> tuple[str, int]:
        """(task, episode) of shard ``index``: task-major, ``cfg.episodes`` shards per task."""
        if not 0 <= index < len(self.cfg.tasks) * self.cfg.episodes:
            raise IndexError(f"shard {index}: expected 0..{len(self.cfg.tasks) * self.cfg.episodes - 1}")
        return self.cfg.tasks[index // self.cfg.episodes], index % self.cfg.episodes

    def collect(self, index: int) -> dict:
        """Collect shard ``index`` (or read it back if done); returns its index record."""
        if self.store.is_done(EPISODES, index):
            return self.store.read_jsonl(EPISODES, index)[0]
        task, e = self.shard(index)
        seed = task_seed(self.cfg, task, e)
        with tempfile.TemporaryDirectory(prefix="ela-collect-") as tmp:
            mcap_tmp = os.path.join(tmp, "episode.mcap")
            with McapRecorder(mcap_tmp) as recorder:
                env = TabletopEnv(
                    task=task,
                    image_size=self.cfg.image_size,
                    recorder=recorder,
                    camera=self.cfg.camera,
                    run_id=self.store.run_id,
                    worker=f"collect{index}",
                )
                env.cfg.frame_every = self.cfg.frame_every
                try:
                    episode = scripted_episode(env, self.translator, seed, self.paraphrases)
                finally:
                    env.close()
            self.store.write_shard(MCAP, index, Path(mcap_tmp).read_bytes(), "mcap")
        self.store.write_shard(FRAMES, index, episode_npz(episode.steps, self.cfg.image_size), "npz")
        record = episode_record(
            episode,
            index,
            _rel(self.store, MCAP, index, "mcap"),
            _rel(self.store, FRAMES, index, "npz"),
            "scripted",
            self.cfg.camera,
        )
        self.store.write_jsonl(EPISODES, index, [record])
        return record


def _rel(store: RunStore, stage: str, index: int, ext: str) -> str:
    return os.path.relpath(store.shard_path(stage, index, ext), store.root)


CollectorActor = ray.remote(num_cpus=1, max_restarts=0)(Collector)


def collect_dataset(cfg: CollectConfig, store: RunStore, on_result=None) -> tuple[str, FleetReport]:
    """Collect ``cfg.episodes`` episodes of every task in ``cfg.tasks`` over ``cfg.actors`` Ray actors
    (Ray must be initialized), then write the dataset index. Returns (index path, the fleet report).
    A rerun with the same store skips the episodes already done."""
    unknown = [t for t in cfg.tasks if t not in TASKS]
    if unknown:
        raise KeyError(f"CollectConfig.tasks: unknown {unknown}; known tasks: {', '.join(TASKS)}")
    shards = range(len(cfg.tasks) * cfg.episodes)
    report = run_fleet(
        lambda slot: CollectorActor.remote(store, cfg),
        "collect",
        shards,
        cfg.actors,
        is_done=lambda i: store.is_done(EPISODES, i),
        on_result=on_result,
        progress="collect",
    )
    return write_index(store, EPISODES, INDEX), report


def write_index(store: RunStore, stage: str, name: str) -> str:
    """Write the records of every finished shard of ``stage`` as the JSONL index ``<run>/<name>``."""
    lines = [json.dumps(r, ensure_ascii=False) + "\n" for r in store.iter_jsonl(stage)]
    return store.write_bytes(name, "".join(lines).encode())


def read_index(index_path: str | os.PathLike) -> list[dict]:
    """The records of a dataset index; errors name the file and the line."""
    path = Path(index_path)
    if not path.is_file():
        raise FileNotFoundError(f"dataset index {path} does not exist")
    records = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        if line.strip():
            try:
                records.append(json.loads(line))
            except ValueError as e:
                raise ValueError(f"{path} line {n}: not valid JSON ({e})") from None
    return records


def load_dataset(
    index_path: str | os.PathLike, images: str = "array", only_success: bool = True
) -> list[dict]:
    """CLIP-RT training samples of a dataset index (scripted, teleop or STD records alike).

    Returns one dict per step: {"image", "instruction", "supervision", "action_id", "task", "episode"}.
    images: "array" gives uint8 [H, W, 3] arrays; "ref" gives "ABS_PATH.npz#ROW" strings
    (ela.workers.cliprt.samples.ImageLoader reads them). only_success: skip unsuccessful episodes
    (and STD trajectories), as training data should; False reads every record.
    Raises FileNotFoundError naming the episode and the file when an episode's npz is missing.
    """
    if images not in ("array", "ref"):
        raise ValueError(f"load_dataset images={images!r}: expected 'array' or 'ref'")
    index_path = Path(index_path)
    samples, cache = [], {}
    for record in read_index(index_path):
        if only_success and not record["success"]:
            continue
        npz = (index_path.parent / record["npz"]).resolve()
        if not npz.is_file():
            raise FileNotFoundError(
                f"{index_path}: episode {record['episode']} ({record['task']}) lists {record['npz']!r}, "
                f"but {npz} does not exist"
            )
        if images == "array" and npz not in cache:  # STD trajectories of one episode share an npz
            cache = {npz: np.load(npz)["images"]}
        frames = cache[npz] if images == "array" else None
        for a in record["actions"]:
            image = frames[a["row"]] if frames is not None else f"{npz}#{a['row']}"
            samples.append(
                {
                    "image": image,
                    "instruction": record["instruction"],
                    "supervision": a["supervision"],
                    "action_id": int(a["action_id"]),
                    "task": record["task"],
                    "episode": record["episode"],
                }
            )
    return samples
