"""Practice dialogs: training dialogs for PROGrasp's modules drawn from the evaluation's own process.

IM-Dial-sim's recorded dialogs stop as soon as one candidate is left and ask only about candidates,
with descriptions that always pick their object out: 1.3 rounds on average, no "which one?" answer.
Algorithm 1 at evaluation always runs T rounds, asks about any box VG proposed (distractors too) and
its learned questioner is often vague, so half the answers ask back. A practice dialog plays that
process on a train scene's graph, which costs nothing to render: T rounds whatever the answers, the
asked object drawn from the candidates or (with ``distractor`` chance) the whole scene, a question
that names it by its bare noun with ``vague`` chance, a target drawn from the candidates. Several
per scene, each its own target and seed.

Region labels follow IM-Dial-sim's R_0..R_N (sim/prograsp/imdial_sim.py): the candidates, then the
ones the answers so far leave possible (a "no" about a distractor or a "which one?" rules nothing
out; a "yes" or an answer that names the target leaves the target alone).
"""

from __future__ import annotations

import random
from collections.abc import Iterable
from dataclasses import dataclass

from ela.platform.checks import at_least, probability
from ela.platform.imdial import IMDialRecord, QARound
from ela.sim.prograsp.sim_user import SimQuestioner, SimUser, SimUserConfig


@dataclass
class PracticeConfig:
    """How practice dialogs are drawn for training (see the module docstring)."""

    dialogs: int = at_least(0, default=6)  # per train scene, each with its own target and seed (0: none)
    rounds: int = at_least(1, default=3)  # T, every practice dialog runs this many rounds
    distractor: float = probability(default=0.3)  # chance a round asks about any object of the scene
    vague: float = probability(default=0.3)  # chance a question names its object by the bare noun
    # chance a question prefers a description by colour or position (sim_user.describe)
    perceivable: float = probability(default=0.7)


def practice_dialog(graph: dict, candidate_ids: list[int], target_id: int, rng: random.Random,
                    verb: str | None = None, cfg: PracticeConfig | None = None,
                    user_config: SimUserConfig | None = None, vocabulary: Iterable[str] | None = None,
                    ) -> tuple[list[QARound], list[list[tuple]], list[int]]:  # fmt: skip
    """One practice dialog of ``cfg.rounds`` rounds about the scene ``graph`` whose user wants
    ``target_id``: (rounds, region labels R_0..R_T as lists of boxes, the object id each round asked
    about). A vague question names only categories of ``vocabulary`` (SimQuestioner's)."""
    cfg = cfg or PracticeConfig()
    box = {o["id"]: tuple(float(v) for v in o["box"]) for o in graph["objects"] if o["box"]}
    questioner = SimQuestioner(graph, rng, verb, cfg.perceivable, cfg.vague, vocabulary)
    user = SimUser(target_id, graph, rng, user_config)
    remaining = list(candidate_ids)
    rounds, labels, asked_ids = [], [[box[i] for i in remaining]], []
    everything = sorted(box)
    for _ in range(cfg.rounds):
        pool = everything if rng.random() < cfg.distractor else list(candidate_ids)
        question, asked = questioner.ask(pool)
        reply = user.reply(question)
        if reply.about_target or reply.names_target:
            remaining = [target_id]
        elif reply.about_target is False:
            remaining = [i for i in remaining if i != asked] or [target_id]
        rounds.append(QARound(question, reply.text, box[asked]))
        labels.append([box[i] for i in remaining])
        asked_ids.append(asked)
    return rounds, labels, asked_ids


def practice_records(record: IMDialRecord, meta: dict, cfg: PracticeConfig, verb: str | None = None,
                     seed: int = 0, vocabulary: Iterable[str] | None = None,
                     ) -> list[IMDialRecord]:  # fmt: skip
    """``cfg.dialogs`` practice dialogs on the scene of ``record`` (its ``<split>.scenes.jsonl`` entry
    ``meta``), as records with the same id and image: targets drawn from the candidates, one seed each;
    vague questions name only categories of ``vocabulary``."""
    graph, candidates = meta["graph"], [int(i) for i in meta["candidate_ids"]]
    box = {o["id"]: tuple(float(v) for v in o["box"]) for o in graph["objects"] if o["box"]}
    out = []
    for k in range(cfg.dialogs):
        rng = random.Random(f"practice:{seed}:{record.id}:{k}")
        target = rng.choice(candidates)
        rounds, labels, _ = practice_dialog(graph, candidates, target, rng, verb, cfg, None, vocabulary)
        out.append(IMDialRecord(record.id, record.image, record.instruction, list(record.candidates),
                                box[target], rounds, labels))  # fmt: skip
    return out
