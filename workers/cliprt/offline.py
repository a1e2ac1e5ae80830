"""The offline check of a CLIP-RT study (DESIGN.md principle 8): before a variant's closed-loop trials,
its top-1 action accuracy on held-out teleoperated steps, one 1/0 per step, to set beside the
majority-action baseline on the same steps (``samples.majority_correct``).

``heldout_correct`` scores a policy checkpoint, CLIP-RT (language or opaque action texts) or BC, on
the held-out samples: 1 where the action it ranks first is the step's ``action_id``. It is a plain
function; the driver runs it as a Ray task beside the trials' resources.
"""

from __future__ import annotations

import numpy as np
import torch

from ela.workers.cliprt.samples import ImageLoader, check_samples, collate

SCORED_KINDS = ("cliprt", "bc")  # the policy kinds with an action ranking to score offline


@torch.no_grad()
def bc_step_correct(
    model, samples: list[dict], batch_size: int = 64, load: ImageLoader | None = None
) -> np.ndarray:
    """``[n]`` 1/0 per sample, in order: whether the BC head's most likely class is its ``action_id``
    (``model``: a ``models.cliprt.bc.BCModel``)."""
    model.eval()
    load = load or ImageLoader()
    ids = torch.as_tensor(model.ids)
    out = [np.zeros(0, dtype=np.int64)]
    for start in range(0, len(samples), batch_size):
        batch = collate(samples[start : start + batch_size], load)
        chosen = ids[model.logits(batch["images"], batch["instructions"]).argmax(dim=1).cpu()]
        out.append((chosen == torch.as_tensor(batch["action_ids"])).numpy().astype(np.int64))
    return np.concatenate(out)


def heldout_correct(
    checkpoint: str,
    kind: str,
    samples: list[dict],
    device: str = "cpu",
    batch_size: int = 64,
    threads: int = 1,
) -> list[int]:
    """The held-out top-1 step outcomes of the policy checkpoint ``checkpoint`` of ``kind`` ("cliprt"
    or "bc"): one 1/0 per sample of ``samples`` (image, instruction, action_id), in order. The
    actions ranked are those the checkpoint stores."""
    from ela.workers.cliprt.learner import step_correct

    torch.set_num_threads(max(1, threads))
    samples = check_samples(list(samples), "heldout")
    if kind == "cliprt":
        from ela.workers.cliprt.policy import Policy

        policy = Policy.from_checkpoint(checkpoint, device=device)
        hits = step_correct(policy.model, samples, policy.texts, policy.ids, batch_size)
    elif kind == "bc":
        from ela.models.cliprt.bc import load_bc

        hits = bc_step_correct(load_bc(checkpoint, device=device), samples, batch_size)
    else:
        raise ValueError(
            f"offline check of {checkpoint!r}: kind {kind!r}, expected one of {list(SCORED_KINDS)}"
        )
    return [int(h) for h in hits]
