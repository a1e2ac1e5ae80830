"""The CLIP-RT learner: contrastive imitation learning (eq. 5.4) in a Ray task or on Ray Train.

A sample is one step of a demonstration (``workers/cliprt/samples.py``: image, instruction,
supervision, action_id).

``CliprtLearner`` is the plain class (one process, no Ray): an optimizer over a :class:`CLIPRT`,
``fit_epoch`` and ``evaluate``. :func:`train_cliprt` runs one worker in a Ray task, or several
data-parallel on Ray Train (gloo on the CPU, DDP through ``ray.train.torch.prepare_model``); the same
worker loop reports loss and held-out accuracy per epoch with a checkpoint, stops on a non-finite loss
keeping the last good checkpoint, and copies the final checkpoint to a given path. A run started again
with the same ``storage_path`` and ``name`` resumes from its last checkpoint.
``LearnerConfig.init_checkpoint`` starts a run from an earlier CLIP-RT checkpoint (finetuning from
pretraining), its logit scale and bias included.
"""

from __future__ import annotations

import contextlib
import io
import math
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ela.models.cliprt.model import (
    CLIPRT,
    CLIPRTConfig,
    check_fits,
    cliprt_from_checkpoint,
    config_from_dict,
    save_cliprt,
    state_hash,
)
from ela.platform.checks import above, at_least, between
from ela.platform.cluster import connect
from ela.platform.home import ela_home
from ela.platform.store import atomic_file
from ela.sim.cliprt.actions import Vocabulary
from ela.workers.cliprt.samples import (
    ImageLoader,
    as_samples,
    check_samples,
    collate,
    majority_correct,
    split_heldout,
)

CHECKPOINT_FILE = "cliprt.pt"  # the model inside each Ray Train checkpoint directory
OPTIMIZER_FILE = "optimizer.pt"  # optimizer state and epoch, for a resumed run


@dataclass
class LearnerConfig:
    epochs: int = at_least(1, default=5)  # passes over the training samples
    batch_size: int = at_least(1, default=32)  # global mini-batch M of eq. 5.4, split evenly over the workers
    lr: float = above(0, default=1e-4)  # AdamW peak learning rate of the weights
    # learning rate of the logit scale and bias of eq. 5.4, on the same schedule (0 = lr): at 1e-4, Adam
    # moves them by about 0.05 over 450 steps, so they would stay at their init
    logit_lr: float = at_least(0, default=1e-2)
    warmup_steps: int = at_least(0, default=0)  # linear warmup from 0, in optimizer steps
    # after warmup: "cosine" (down to final_lr_ratio of the peak at the last step) or "constant"
    schedule: str = "cosine"
    # the cosine's last learning rate, as a share of the peak
    final_lr_ratio: float = between(0, 1, default=0.1)
    # AdamW weight decay on matrices (not on norms, biases, scale)
    weight_decay: float = at_least(0, default=0.1)
    max_grad_norm: float = at_least(0, default=1.0)  # gradient clipping (0 = off)
    # share of episodes held out when no held-out samples are given
    heldout_fraction: float = between(0, 1, high_open=True, default=0.1)
    num_workers: int = at_least(1, default=1)  # data-parallel replicas: more than one runs on Ray Train (DDP)
    # CPUs each worker reserves and torch threads it uses; 0 = the cluster's CPUs split over the workers,
    # at most one node's (a task runs on one node)
    cpus_per_worker: int = at_least(0, default=0)
    ray_train: bool = False  # one worker on Ray Train's TorchTrainer too (else a plain Ray task, which
    # starts in about a second instead of tens of seconds; the same loop, checkpoints and resume)
    use_gpu: bool = False  # one GPU per worker (NCCL) instead of the CPU (gloo)
    storage_path: str = ""  # Ray Train storage (absolute local path); "" = ELA_HOME/ray_train
    name: str = ""  # run name under storage_path; "" = a fresh one (set it to resume a run)
    keep_checkpoints: int = at_least(1, default=2)  # Ray Train checkpoints kept (the latest ones)
    eval_batch_size: int = at_least(1, default=64)  # held-out steps per forward pass
    seed: int = at_least(0, default=0)  # model init, shuffling and the held-out split
    init_checkpoint: str = ""  # a CLIP-RT checkpoint to start from (all weights, logit scale and bias;
    # the backbone's `pretrained` is then not loaded); "" = the model config's backbone


# --- the plain learner ---------------------------------------------------------------------------------


def build_model(model_cfg: CLIPRTConfig, cfg: LearnerConfig) -> CLIPRT:
    """The model a run starts from: the CLIP-RT checkpoint ``cfg.init_checkpoint`` (its weights,
    logit scale and bias; it must fit ``model_cfg``), else ``model_cfg`` built fresh."""
    if cfg.init_checkpoint:
        return cliprt_from_checkpoint(model_cfg, cfg.init_checkpoint)
    return CLIPRT(model_cfg)


SCHEDULES = ("cosine", "constant")  # LearnerConfig.schedule


def check_learner_config(cfg: LearnerConfig) -> None:
    """Raise ValueError naming the field when ``cfg`` holds a value the learner cannot use."""
    if cfg.schedule not in SCHEDULES:
        raise ValueError(f"LearnerConfig.schedule={cfg.schedule!r}: expected one of {list(SCHEDULES)}")


def _param_groups(model: torch.nn.Module, cfg: LearnerConfig) -> list[dict]:
    """AdamW's groups: matrices with weight decay; norms, biases and embeddings without; the logit
    scale and bias without, at ``cfg.logit_lr`` (each group's ``role`` says which rate it follows)."""
    decay, no_decay, logit = [], [], []
    for name, param in model.named_parameters():
        if param.requires_grad:
            if "logit_scale" in name or "logit_bias" in name:
                logit.append(param)
            else:
                plain = param.ndim < 2 or "embedding" in name
                (no_decay if plain else decay).append(param)
    groups = [
        {"params": decay, "weight_decay": cfg.weight_decay, "role": "weights"},
        {"params": no_decay, "weight_decay": 0.0, "role": "weights"},
        {"params": logit, "weight_decay": 0.0, "role": "logit"},
    ]
    return [g for g in groups if g["params"]]


class NonFiniteLoss(RuntimeError):
    """The loss became NaN or infinite at (epoch, step); the weights of that step are not kept."""


class CliprtLearner:
    """AdamW over a CLIPRT; ``train_module`` may be its DDP wrapper (same parameters).

    ``rank``/``world`` pick this replica's slice of each global mini-batch; ``all_reduce`` (a
    function summing a float tensor over replicas, identity by default) keeps the replicas agreeing
    on means and on when to stop.
    """

    def __init__(
        self,
        model: CLIPRT,
        cfg: LearnerConfig,
        train_module: torch.nn.Module | None = None,
        rank: int = 0,
        world: int = 1,
        all_reduce: Any = None,
    ):
        if cfg.batch_size % world or cfg.batch_size < world:
            raise ValueError(
                f"LearnerConfig.batch_size={cfg.batch_size}: expected a multiple of num_workers={world}"
            )
        self.model, self.cfg, self.rank, self.world = model, cfg, rank, world
        self.train_module = train_module or model
        self.all_reduce = all_reduce or (lambda t: t)
        check_learner_config(cfg)
        self.optimizer = torch.optim.AdamW(
            _param_groups(model, cfg),
            lr=cfg.lr,
            betas=(0.9, 0.98),
            fused=model.device.type in ("cpu", "cuda"),
        )
        self.step = 0
        # optimizer steps of the whole run, set by the first fit_epoch (where the cosine ends)
        self.total_steps = 0
        self.load = ImageLoader()

    def lr_factor(self, step: int) -> float:
        """The share of the peak learning rate at optimizer step ``step``: a linear warmup over
        ``warmup_steps``, then constant, or a cosine from 1 to ``final_lr_ratio`` at the run's last step."""
        cfg, warm = self.cfg, self.cfg.warmup_steps
        if warm and step < warm:
            return (step + 1) / warm
        if cfg.schedule == "constant" or self.total_steps <= warm + 1:
            return 1.0
        progress = min(1.0, (step - warm) / (self.total_steps - warm - 1))
        return cfg.final_lr_ratio + (1 - cfg.final_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress))

    def lr_at(self, step: int) -> float:
        """The weights' learning rate at optimizer step ``step`` (``lr`` times :meth:`lr_factor`)."""
        return self.cfg.lr * self.lr_factor(step)

    def train_step(self, batch: dict[str, Any], epoch: int) -> float:
        """One optimizer step on this replica's part of a mini-batch; returns the mean loss of all.

        Raises :class:`NonFiniteLoss` (on every replica) before the step when any replica's loss
        is not finite, so the weights stay those of the last good step.
        """
        self.train_module.train()
        for group in self.optimizer.param_groups:
            peak = (self.cfg.logit_lr or self.cfg.lr) if group.get("role") == "logit" else self.cfg.lr
            group["lr"] = peak * self.lr_factor(self.step)  # this config's rates, on a resume too
        loss = self.train_module(*self.model.batch_inputs(batch))
        value = loss.detach().float().cpu()
        stats = self.all_reduce(
            torch.stack([value if value.isfinite() else torch.tensor(0.0), (~value.isfinite()).float()])
        )
        if stats[1] > 0:
            raise NonFiniteLoss(
                f"non-finite loss at epoch {epoch}, step {self.step} ({int(stats[1])} replicas)"
            )
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.max_grad_norm:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.max_grad_norm)
        self.optimizer.step()
        self.model.clamp_logit_scale()
        self.step += 1
        return float(stats[0]) / self.world

    def batches(self, n: int, epoch: int) -> list[np.ndarray]:
        """This replica's sample indices per step: global batches of a ``seed + epoch`` shuffle."""
        order = np.random.default_rng(self.cfg.seed + epoch).permutation(n)
        size = min(self.cfg.batch_size, n - n % self.world)
        per = size // self.world
        return [
            np.sort(order[start : start + size][self.rank * per : (self.rank + 1) * per])
            for start in range(0, n - size + 1, size)
        ]

    def fit_epoch(self, samples: list[dict], epoch: int) -> dict[str, float]:
        """One pass over ``samples`` (full batches only); returns ``{"loss", "lr", "steps"}``."""
        if len(samples) < self.world:
            raise ValueError(f"training set: {len(samples)} samples, expected at least {self.world}")
        self.total_steps = self.total_steps or self.cfg.epochs * len(self.batches(len(samples), 0))
        losses = [
            self.train_step(collate([samples[i] for i in idx], self.load), epoch)
            for idx in self.batches(len(samples), epoch)
        ]
        return {"loss": float(np.mean(losses)), "lr": self.lr_at(self.step), "steps": self.step}

    @torch.no_grad()
    def evaluate(
        self, samples: list[dict], action_texts: list[str], action_ids: list[int]
    ) -> dict[str, float]:
        """Held-out accuracy: argmax over the K action embeddings vs the true ``action_id``.

        Each replica scores its share (every ``world``-th sample); counts are summed over replicas.
        """
        mine = samples[self.rank :: self.world]
        hits = step_correct(self.model, mine, action_texts, action_ids, self.cfg.eval_batch_size, self.load)
        total = self.all_reduce(torch.tensor([float(hits.sum()), float(len(mine))]))
        return {
            "heldout_accuracy": float(total[0] / max(1.0, float(total[1]))),
            "heldout_steps": int(total[1]),
        }


@torch.no_grad()
def step_correct(
    model: CLIPRT,
    samples: list[dict],
    action_texts: list[str],
    action_ids: list[int],
    batch_size: int = 64,
    load: ImageLoader | None = None,
) -> np.ndarray:
    """``[n]`` 1/0 per sample, in order: whether the action ranked first among the K actions
    (``action_texts``/``action_ids``) for the sample's image and instruction is its ``action_id``
    (the held-out top-1 step accuracy's units; the offline check pairs them with a baseline's)."""
    model.eval()
    load = load or ImageLoader()
    actions = model.encode_actions(action_texts, action_ids)
    ids = torch.as_tensor(action_ids)
    out = [np.zeros(0, dtype=np.int64)]
    for start in range(0, len(samples), batch_size):
        batch = collate(samples[start : start + batch_size], load)
        logits = model.similarity(model.encode_context(batch["images"], batch["instructions"]), actions)
        chosen = ids[logits.argmax(dim=1).cpu()]
        out.append((chosen == torch.as_tensor(batch["action_ids"])).numpy().astype(np.int64))
    return np.concatenate(out)


# --- Ray Train ---------------------------------------------------------------------------------------


@dataclass
class LearnerResult:
    """What :func:`train_cliprt` hands back to the driver."""

    checkpoint: str  # the final model file: out_path if given, else inside the Ray checkpoint
    metrics: dict = field(default_factory=dict)  # the last report (epoch, loss, heldout_accuracy, ...)
    history: list[dict] = field(default_factory=list)  # one metrics dict per finished epoch
    stopped: str = ""  # "" when every epoch ran; else why training stopped (e.g. a NaN loss)
    rank_hashes: list[str] = field(default_factory=list)  # sha256 of each replica's final weights
    run_dir: str = ""  # the run's checkpoint directory (storage_path/name)


def _reducer(world: int, device: torch.device):
    def all_reduce(t: torch.Tensor) -> torch.Tensor:
        if world == 1:
            return t
        t = t.to(device).clone()
        torch.distributed.all_reduce(t)
        return t.cpu()

    return all_reduce


def _cpu_copy(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """A copy of the weights in host memory (the last good state, kept while the next epoch runs)."""
    return {k: v.detach().to("cpu", copy=True) for k, v in model.state_dict().items()}


def _gather_hashes(model: CLIPRT, world: int) -> list[str]:
    mine = state_hash(model)
    if world == 1:
        return [mine]
    out: list[Any] = [None] * world
    torch.distributed.all_gather_object(out, mine)
    return [str(h) for h in out]


class RayTrainSession:
    """What the worker loop needs from its runner, on Ray Train: rank, world size, device, the run's
    latest checkpoint folder, DDP wrapping, and reporting an epoch's metrics with a checkpoint folder."""

    def __init__(self) -> None:
        import ray.train
        import ray.train.torch

        context = ray.train.get_context()
        self.rank, self.world = context.get_world_rank(), context.get_world_size()
        self.device = ray.train.torch.get_device()

    @contextlib.contextmanager
    def latest(self) -> Iterator[Path | None]:
        import ray.train

        checkpoint = ray.train.get_checkpoint()
        if checkpoint is None:
            yield None
            return
        with checkpoint.as_directory() as folder:
            yield Path(folder)

    def prepare(self, model: torch.nn.Module) -> torch.nn.Module:
        import ray.train.torch

        return ray.train.torch.prepare_model(model, move_to_device=False)

    def report(self, metrics: dict, folder: str | None) -> None:
        import ray.train

        checkpoint = ray.train.Checkpoint.from_directory(folder) if folder else None
        ray.train.report(metrics, checkpoint=checkpoint)


class TaskSession:
    """The same for one worker in a plain process (a Ray task): checkpoint folders
    ``<run_dir>/checkpoint_<n>`` (each written under a temporary name and renamed), the latest
    ``keep`` of them kept; a run started again with the same ``run_dir`` resumes from the newest."""

    rank, world = 0, 1

    def __init__(self, run_dir: str | Path, keep: int, device: str = "cpu"):
        self.run_dir, self.keep, self.device = Path(run_dir), max(1, keep), torch.device(device)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.metrics: dict = {}
        self.checkpoint: Path | None = self._folders()[-1] if self._folders() else None

    def _folders(self) -> list[Path]:
        return sorted(p for p in self.run_dir.glob("checkpoint_*") if p.is_dir() and ".tmp" not in p.name)

    @contextlib.contextmanager
    def latest(self) -> Iterator[Path | None]:
        yield self.checkpoint

    def prepare(self, model: torch.nn.Module) -> torch.nn.Module:
        return model

    def report(self, metrics: dict, folder: str | None) -> None:
        self.metrics = metrics
        if folder is None:
            return
        folders = self._folders()
        number = int(folders[-1].name.split("_")[-1]) + 1 if folders else 0
        target = self.run_dir / f"checkpoint_{number:06d}"
        tmp = self.run_dir / f"{target.name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(folder, tmp)
        tmp.rename(target)
        self.checkpoint = target
        for old in [*folders, target][: -self.keep]:
            shutil.rmtree(old, ignore_errors=True)


def _report(
    session, model: CLIPRT, learner: CliprtLearner, metrics: dict, history: list, actions: list[dict]
) -> None:
    """Report on every replica; rank 0 attaches the checkpoint (with the policy's ``actions``) and the
    optimizer state."""
    if session.rank != 0:
        session.report(metrics, None)
        return
    with tempfile.TemporaryDirectory(prefix="cliprt-ckpt-") as tmp:
        scalars = {k: v for k, v in metrics.items() if isinstance(v, (int, float, str))}
        meta = {"learner": asdict(learner.cfg), **scalars}
        save_cliprt(model, Path(tmp) / CHECKPOINT_FILE, actions, meta=meta)
        if not metrics.get("stopped"):
            state = {"optimizer": learner.optimizer.state_dict(), "step": learner.step, "history": history}
            torch.save(state, Path(tmp) / OPTIMIZER_FILE)
        session.report({**metrics, "history": history}, tmp)


def _resume(session, model: CLIPRT, learner: CliprtLearner) -> tuple[int, list[dict]]:
    """Load the run's latest checkpoint, if any; (epochs done, history)."""
    from ela.models.cliprt.model import read_cliprt

    with session.latest() as folder:
        if folder is None:
            return 0, []
        ckpt = read_cliprt(Path(folder) / CHECKPOINT_FILE)
        ckpt.load_into(model)
        opt_file = Path(folder) / OPTIMIZER_FILE
        if not opt_file.is_file():  # a stopped run: start again from its last good weights
            return int(ckpt.extra.get("epoch", 0)), []
        state = torch.load(opt_file, map_location="cpu", weights_only=True)
    learner.optimizer.load_state_dict(state["optimizer"])
    learner.step = int(state["step"])
    return int(ckpt.extra.get("epoch", 0)), list(state["history"])


def train_loop_per_worker(config: dict, session: RayTrainSession | TaskSession | None = None) -> None:
    """The worker function (Ray Train's, or a task's with a :class:`TaskSession`): build, (resume,)
    train, evaluate and report every epoch."""
    import ray

    session = session or RayTrainSession()
    rank, world, device = session.rank, session.world, session.device
    cfg = LearnerConfig(**config["learner"])
    model_cfg = config_from_dict(config["model"])
    torch.set_num_threads(max(1, cfg.cpus_per_worker))
    model_cfg.clip.device = str(device)
    torch.manual_seed(cfg.seed)  # the same init everywhere; DDP also broadcasts rank 0's weights
    model = build_model(model_cfg, cfg)
    learner = CliprtLearner(model, cfg, rank=rank, world=world, all_reduce=_reducer(world, device))
    start, history = _resume(session, model, learner)
    learner.train_module = session.prepare(model)
    samples, heldout = ray.get(config["train_ref"]), ray.get(config["heldout_ref"])
    actions = config["actions"]
    texts, ids = [a["text"] for a in actions], [a["id"] for a in actions]
    majority = config.get("heldout_majority")  # the caller's baseline, else counted on these samples
    majority = heldout_majority(samples, heldout) if majority is None else float(majority)
    last_good = (_cpu_copy(model), {"epoch": start})
    stopped = ""
    progress = epoch_progress(config.get("progress") or {}, cfg.epochs, rank)
    for epoch in range(start, cfg.epochs):
        try:
            metrics = learner.fit_epoch(samples, epoch)
        except NonFiniteLoss as e:
            stopped = str(e)
            break
        metrics.update(
            epoch=epoch + 1, logit_scale=model.logit_scale.item(), logit_bias=model.logit_bias.item()
        )
        if heldout:
            metrics.update(learner.evaluate(heldout, texts, ids))
            if majority is not None:  # the offline check's baseline beside it, on every epoch's curve
                metrics["heldout_majority"] = majority
        history.append(metrics)
        if epoch + 1 == cfg.epochs:
            metrics = {**metrics, "rank_hashes": _gather_hashes(model, world), "stopped": ""}
        _report(session, model, learner, metrics, history, actions)
        progress(history[-1])
        last_good = (_cpu_copy(model), metrics)
    progress.close()
    if start >= cfg.epochs and history:  # resumed a run whose every epoch was done (killed before its
        # driver took the result): report its end again, so the result holds its metrics and history
        metrics = {**history[-1], "rank_hashes": _gather_hashes(model, world), "stopped": ""}
        _report(session, model, learner, metrics, history, actions)
    if stopped:  # keep the last good weights as the run's final checkpoint, and say why
        model.load_state_dict(last_good[0])
        metrics = {**last_good[1], "stopped": stopped, "rank_hashes": _gather_hashes(model, world)}
        _report(session, model, learner, metrics, history, actions)


def heldout_majority(train: list[dict], heldout: list[dict]) -> float | None:
    """The held-out accuracy of each task's most frequent training action (the reference baseline of
    the offline check), or None when there are no held-out steps or a sample has no ``task``."""
    if not heldout or any("task" not in s for s in (*train, *heldout)):
        return None
    return float(majority_correct(train, heldout).mean())


def epoch_progress(spec: dict, epochs: int, rank: int = 0):
    """Rank 0's per-epoch progress (a log line, and the bus when ``spec`` names a hub); the others' none.
    ``spec``: the study's ``{"hub", "run_id", "name"}`` (orchestration/cliprt/study.py ``_progress``)."""
    from ela.platform.progress import EpochProgress

    if rank != 0:
        return EpochProgress("", epochs, stream=io.StringIO())  # rank 0 speaks for the replicas

    name = str(spec.get("name") or "cliprt")
    worker = name.replace("/", "-")
    return EpochProgress(f"train {name}", epochs, spec.get("hub"), spec.get("run_id", ""), "learner", worker)


def _train_task(config: dict, run_dir: str, keep: int, device: str) -> tuple[dict, str | None]:
    """One worker in a Ray task: the loop with a :class:`TaskSession`; (last metrics, checkpoint folder)."""
    session = TaskSession(run_dir, keep, device)
    train_loop_per_worker(config, session)
    return session.metrics, str(session.checkpoint) if session.checkpoint else None


def validate_backbone(model_cfg: CLIPRTConfig) -> None:
    """Fail before training when the backbone cannot be built: unknown name, bad tag, missing or
    mismatched checkpoint (the errors of ``create_clip``, naming the file or the architecture)."""
    import open_clip

    from ela.models.clip.model import model_config_of
    from ela.models.cliprt.model import check_config

    check_config(model_cfg)
    model_config_of(model_cfg.clip)  # unknown architecture -> ValueError listing open_clip's
    pretrained = model_cfg.clip.pretrained
    if pretrained.startswith("ela-sim"):  # pretrain_clip.py's names of the cached sim pretrainings
        raise ValueError(
            f"ClipConfig.pretrained={pretrained!r} names a sim-pretrained CLIP; the driver resolves it "
            "to a checkpoint path (ela.orchestration.commands.pretrain_clip.resolve_clip) before training"
        )
    if pretrained and not Path(pretrained).exists() and ("/" in pretrained or pretrained.endswith(".pt")):
        raise FileNotFoundError(f"ClipConfig.pretrained={pretrained!r}: no such checkpoint file")
    if pretrained and Path(pretrained).is_file():
        CLIPRT(model_cfg)  # loads and checks the file against the architecture
    elif pretrained and pretrained not in open_clip.list_pretrained_tags_by_model(model_cfg.clip.name):
        raise ValueError(
            f"ClipConfig.pretrained={pretrained!r} is neither a file nor an open_clip tag of "
            f"{model_cfg.clip.name!r}; tags: {open_clip.list_pretrained_tags_by_model(model_cfg.clip.name)}"
        )


def check_init_checkpoint(model_cfg: CLIPRTConfig, path: str) -> None:
    """Fail before training when ``LearnerConfig.init_checkpoint`` is missing, not a CLIP-RT
    checkpoint, or of another architecture or action text than ``model_cfg``."""
    try:
        check_fits(model_cfg, path)
    except (FileNotFoundError, ValueError) as e:
        raise type(e)(f"LearnerConfig.init_checkpoint={path!r}: {e}") from None


def check_vocabulary(vocabulary: Vocabulary, samples: list[dict]) -> None:
    """Fail before training when a sample's ``action_id`` is not an id of ``vocabulary`` (data
    collected with another action vocabulary); the error names the vocabulary's file."""
    if not isinstance(vocabulary, Vocabulary) or not len(vocabulary):
        raise ValueError(f"vocabulary: expected a non-empty Vocabulary, got {vocabulary!r:.80}")
    unknown = sorted({int(s["action_id"]) for s in samples} - set(vocabulary.ids))
    if unknown:
        raise ValueError(
            f"samples: action ids {unknown[:10]} are not in the action vocabulary {vocabulary.source} "
            f"(ids {vocabulary.ids[:10]}{'...' if len(vocabulary) > 10 else ''}); were they collected "
            "with another?"
        )


def train_cliprt(
    samples: Any,
    vocabulary: Vocabulary,
    model_cfg: CLIPRTConfig | None = None,
    cfg: LearnerConfig | None = None,
    heldout: list[dict] | None = None,
    out_path: str | Path | None = None,
    progress: dict | None = None,
    majority: float | None = None,
) -> LearnerResult:
    """Train CLIP-RT with contrastive imitation learning on Ray Train; returns a :class:`LearnerResult`.

    ``samples``: a list of sample dicts (module docstring) or a Ray Dataset of them (materialized
    here: keep images as shard paths so the rows stay small). ``vocabulary``: the K language actions
    of the policy (the driver's choice, ``sim.cliprt.actions.load_vocabulary``): the held-out
    accuracy picks from them, every sample's ``action_id`` must be one of their ids, and every
    checkpoint stores them. ``heldout``: held-out samples; None splits ``cfg.heldout_fraction`` of
    the episodes off ``samples``.
    ``out_path``: where the final checkpoint is copied. ``cfg.init_checkpoint``: a CLIP-RT checkpoint
    to start from, checked against ``model_cfg`` here. Runs on the Ray this driver is connected to
    (or starts one locally). ``progress``: ``{"hub", "run_id", "name"}`` of the driver's bus, where
    rank 0 publishes each epoch (``platform/progress.py`` ``EpochProgress``; a log line without it).
    ``majority``: the held-out majority-action accuracy logged beside every epoch's (the study's, counted
    on its demonstrations, so that the curve and the offline check share one baseline); None counts it
    on ``samples``.
    """
    import ray
    from ray.train import CheckpointConfig, FailureConfig, RunConfig, ScalingConfig
    from ray.train.torch import TorchConfig, TorchTrainer

    model_cfg, cfg = model_cfg or CLIPRTConfig(), cfg or LearnerConfig()
    samples = check_samples(as_samples(samples), "samples")
    if heldout is None:
        samples, heldout = split_heldout(samples, cfg.heldout_fraction, cfg.seed)
    heldout = check_samples(list(heldout), "heldout")
    check_vocabulary(vocabulary, samples + heldout)
    if len(samples) < cfg.batch_size:
        raise ValueError(
            f"samples: {len(samples)} training samples, fewer than LearnerConfig.batch_size={cfg.batch_size}"
        )
    if cfg.init_checkpoint:  # the file holds every weight: check it, and load no backbone
        check_init_checkpoint(model_cfg, cfg.init_checkpoint)
        model_cfg = replace(model_cfg, clip=replace(model_cfg.clip, pretrained=""))
    validate_backbone(model_cfg)
    connect(local_ok=True)  # the cluster a driver is on, else an in-process one on 127.0.0.1
    if cfg.cpus_per_worker <= 0:  # alone on the cluster: its CPUs split over the workers, at most a node's
        cpus = int(ray.cluster_resources().get("CPU", 1))
        node = max((int(n["Resources"].get("CPU", 0)) for n in ray.nodes() if n.get("Alive")), default=1)
        cfg = replace(cfg, cpus_per_worker=max(1, min(node, cpus // cfg.num_workers)))
    storage = Path(cfg.storage_path or ela_home() / "ray_train").resolve()
    name = cfg.name or f"cliprt-{uuid.uuid4().hex[:8]}"
    loop_config = {
        "learner": asdict(cfg),
        "model": asdict(model_cfg),
        "train_ref": ray.put(samples),
        "heldout_ref": ray.put(heldout),
        "actions": vocabulary.records(),
        "progress": {"hub": None, "run_id": "", "name": name, **(progress or {})},
        "heldout_majority": majority,
    }
    if cfg.num_workers == 1 and not cfg.ray_train:
        task = ray.remote(_train_task).options(
            num_cpus=cfg.cpus_per_worker, num_gpus=1 if cfg.use_gpu else 0, max_retries=0
        )
        device = "cuda" if cfg.use_gpu else "cpu"
        metrics, folder = ray.get(task.remote(loop_config, str(storage / name), cfg.keep_checkpoints, device))
        return _collect(metrics, folder, out_path, storage / name)
    trainer = TorchTrainer(
        train_loop_per_worker,
        train_loop_config=loop_config,
        torch_config=TorchConfig(backend="nccl" if cfg.use_gpu else "gloo"),
        scaling_config=ScalingConfig(
            num_workers=cfg.num_workers,
            use_gpu=cfg.use_gpu,
            resources_per_worker={"CPU": cfg.cpus_per_worker},
        ),
        run_config=RunConfig(
            name=name,
            storage_path=str(storage),
            failure_config=FailureConfig(max_failures=0),
            checkpoint_config=CheckpointConfig(num_to_keep=max(1, cfg.keep_checkpoints)),
        ),
    )
    result = trainer.fit()
    return _collect(
        result.metrics, result.checkpoint.path if result.checkpoint else None, out_path, storage / name
    )


def _collect(
    metrics: dict | None, folder: str | None, out_path: str | Path | None, run_dir: Path
) -> LearnerResult:
    metrics = dict(metrics or {})
    if folder is None:
        raise RuntimeError(f"training run {str(run_dir)!r} ended without a checkpoint (metrics {metrics})")
    source = Path(folder) / CHECKPOINT_FILE
    target = source
    if out_path is not None:
        target = Path(out_path)
        with atomic_file(target) as out, source.open("rb") as src:
            shutil.copyfileobj(src, out)
    return LearnerResult(
        checkpoint=str(target),
        metrics={k: v for k, v in metrics.items() if k != "history"},
        history=list(metrics.get("history", [])),
        stopped=str(metrics.get("stopped", "")),
        rank_hashes=list(metrics.get("rank_hashes", [])),
        run_dir=str(run_dir),
    )
