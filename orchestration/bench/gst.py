"""``ela bench gst``: GST's dialog generation speed.

(a) Incremental decoding with the key-value cache against recomputing the whole prefix at every step,
    on the same model, inputs and seeds: the outputs must be identical (goal: ≥ 3× faster).
(b) Scoring VisDial's 100 answer options of a round (the evaluation and the attacks): the context's
    keys and values stored once for its 100 options (``Memory.repeat``) against a copy per option, as
    the decoder read them before; the scores must be identical.
(c) Dialogs per second with 1 and 2 generator actors over the same shards of unlabeled images on the
    local Ray (the scaling ratio; two cores here).
Models have random weights of the default preset's size: speed does not depend on what they learned.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch
from rich.console import Console
from rich.table import Table

from ela.models.decoding import SamplingConfig, sample
from ela.models.dialog import DialogModel, DialogModelConfig
from ela.models.text import WordTokenizer

WORDS = "what color is the mug bowl red blue green how many are there left right of it yes no"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--batch", type=int, default=64, help="dialogs decoded together")
    parser.add_argument("--max-len", type=int, default=25, help="tokens per generated sequence")
    parser.add_argument("--repeats", type=int, default=3, help="timed repetitions of the decoding case")
    parser.add_argument("--rounds-scored", type=int, default=16, help="rounds of 100 options scored together")
    parser.add_argument("--images", type=int, default=48, help="unlabeled images for the actor case")
    parser.add_argument("--rounds", type=int, default=5, help="rounds per generated dialog")
    parser.add_argument("--d-model", type=int, default=128, help="dialog model width")


def _model(tok: WordTokenizer, d_model: int, max_len: int) -> DialogModel:
    torch.manual_seed(0)
    cfg = DialogModelConfig(
        vocab_size=len(tok), region_dim=128, d_model=d_model, n_heads=4, max_target=max_len
    )
    return DialogModel(cfg).eval()


def bench_cache(args, tok: WordTokenizer) -> tuple[float, float, bool]:
    """(seconds with cache, seconds recomputing, same outputs) for one batch of sequences."""
    model = _model(tok, args.d_model, args.max_len)
    regions = torch.randn(args.batch, 65, 128)
    context = torch.randint(6, len(tok), (args.batch, 60))
    memory = model.encode(regions, context)
    eos_free = {"temperature": 0.7, "top_k": 7, "max_len": args.max_len, "block_ngram": 4}
    times, outs = {}, {}
    for use_cache in (True, False):
        cfg = SamplingConfig(use_cache=use_cache, **eos_free)
        best = float("inf")
        for _ in range(args.repeats):
            start = time.perf_counter()
            outs[use_cache] = sample(
                model, memory, tok.bos_id, tok.eos_id, cfg, generator=torch.Generator().manual_seed(1)
            )
            best = min(best, time.perf_counter() - start)
        times[use_cache] = best
    return times[True], times[False], outs[True] == outs[False]


def bench_scoring(args, tok: WordTokenizer) -> tuple[float, float, bool]:
    """(seconds with one stored memory per context, seconds with a copy per option, the same scores
    within 1e-5: on a CPU they agree to the bit) for
    ``rounds_scored`` rounds of 100 options of 1-5 words, on one thread as the evaluator tasks run."""
    model = _model(tok, args.d_model, args.max_len)
    gen = torch.Generator().manual_seed(0)
    b, k = args.rounds_scored, 100
    regions = torch.randn(b, 65, 128, generator=gen)
    context = torch.randint(6, len(tok), (b, 60), generator=gen)
    lengths = torch.randint(1, 6, (b * k,), generator=gen)
    options = torch.zeros(b * k, 7, dtype=torch.long)
    for row, n in enumerate(lengths.tolist()):
        options[row, 0], options[row, n + 1] = tok.bos_id, tok.eos_id
        options[row, 1 : n + 1] = torch.randint(6, len(tok), (n,), generator=gen)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    times, scores = {}, {}
    try:
        with torch.no_grad():
            # the baseline: every decoder row's own copy of its context's keys and values
            copied = lambda m: m.repeat(k).select(torch.arange(b * k))  # noqa: E731
            for name, expand in (("shared", lambda m: m.repeat(k)), ("copied", copied)):
                best = float("inf")
                for _ in range(args.repeats):
                    start = time.perf_counter()
                    memory = expand(model.encode(regions, context))
                    scores[name] = model.token_logprobs(memory, options).sum(-1)
                    best = min(best, time.perf_counter() - start)
                times[name] = best
    finally:
        torch.set_num_threads(threads)
    return (
        times["shared"],
        times["copied"],
        torch.allclose(scores["shared"], scores["copied"], rtol=0, atol=1e-5),
    )


def bench_actors(args, tok: WordTokenizer, folder: Path) -> dict[int, float]:
    """Dialogs per second with 1 and 2 generator actors."""
    from ela.platform.cluster import connect
    from ela.platform.store import RunStore
    from ela.workers.fleet import run_fleet
    from ela.workers.gst.actors import GenerationActor

    connect(local_ok=True, num_cpus=2, log_to_driver=False)
    path = folder / "model.pt"
    _model(tok, args.d_model, args.max_len).save(path, tok)
    regions = {i: torch.randn(65, 128) for i in range(args.images)}
    images = [{"image_id": i, "caption": "a table with a red mug"} for i in range(args.images)]
    shard = max(1, args.images // 8)
    shards = [images[i : i + shard] for i in range(0, len(images), shard)]
    sampling = SamplingConfig(max_len=args.max_len)
    rates = {}
    for n in (1, 2):
        store = RunStore(f"bench-gst-{n}", home=str(folder))
        start = time.perf_counter()

        def make(slot, store=store):
            return GenerationActor.remote(store, str(path), str(path), sampling, regions)

        run_fleet(make, "generate_shard", list(range(len(shards))), n_actors=n,
                  args=lambda k: ("silver", k, shards[k], args.rounds, 0))  # fmt: skip
        rates[n] = args.images / (time.perf_counter() - start)
    return rates


def ratio_table(title: str, what: str, unit: str, baseline: tuple[str, float, float],
                other: tuple[str, float, float]) -> Table:  # fmt: skip
    """One case against its baseline: (label, seconds, items) each, the ratio of their seconds."""
    table = Table(title=title)
    for col in (what, "seconds", f"{unit}/s", "ratio"):
        table.add_column(col, justify="right")
    for (label, seconds, items), ratio in ((baseline, 1.0), (other, baseline[1] / other[1])):
        table.add_row(label, f"{seconds:.3f}", f"{items / seconds:.1f}", f"{ratio:.2f}x")
    return table


def run(args: argparse.Namespace) -> int:
    tok = WordTokenizer.build([WORDS, " ".join(f"word{i}" for i in range(600))])  # SimDial's vocabulary size
    console = Console()
    cached, naive, same = bench_cache(args, tok)
    title = f"incremental decoding: {args.batch} sequences x {args.max_len} tokens, one process"
    baseline = ("recompute prefix (baseline)", naive, args.batch)
    console.print(
        ratio_table(title, "decoder", "sequences", baseline, ("key-value cache", cached, args.batch))
    )
    console.print(f"same outputs with and without the cache: {'yes' if same else 'NO'} (goal: >= 3x faster)")
    shared, copied, same_scores = bench_scoring(args, tok)
    rounds = args.rounds_scored
    title = f"answer-option scoring: {rounds} rounds x 100 options, one thread"
    console.print(ratio_table(title, "memory", "rounds", ("a copy per option (baseline)", copied, rounds),
                              ("one per context", shared, rounds)))  # fmt: skip
    console.print(f"same scores with one memory per context: {'yes' if same_scores else 'NO'}")
    with tempfile.TemporaryDirectory() as tmp:
        rates = bench_actors(args, tok, Path(tmp))
    table = Table(title=f"silver dialog generation: {args.images} images x {args.rounds} rounds")
    for col in ("generator actors", "dialogs/s", "ratio"):
        table.add_column(col, justify="right")
    table.add_row("1 (baseline)", f"{rates[1]:.2f}", "1.00x")
    table.add_row("2", f"{rates[2]:.2f}", f"{rates[2] / rates[1]:.2f}x")
    console.print(table)
    return 0 if same and same_scores else 1
