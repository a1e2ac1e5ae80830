"""A supervised fleet of Ray actors that turns numbered shards into finished shards exactly once.

The pattern of Ray's design docs: a cap on tasks in flight with ``ray.wait`` (backpressure), one
object per task, and a supervisor that notices a dead actor, replaces it and resubmits its shard.
Exactly-once comes from the run store: a worker writes its shard atomically and records it in the
manifest; a shard already done is skipped, so a retried shard never duplicates.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import ray
from ray.exceptions import ActorDiedError, ActorUnavailableError, RayActorError

from ela.platform.progress import Progress

log = logging.getLogger(__name__)
DEAD = (RayActorError, ActorDiedError, ActorUnavailableError)


@dataclass
class FleetReport:
    results: dict[int, Any] = field(default_factory=dict)  # shard index → what the worker returned
    skipped: list[int] = field(default_factory=list)  # shards already done before this run
    restarts: int = 0  # actors replaced after they died
    peak_in_flight: int = 0  # most tasks submitted and not yet collected at once (the backpressure cap holds)


def run_fleet(
    make_actor: Callable[[int], Any],
    method: str,
    shards: Sequence[int],
    n_actors: int,
    is_done: Callable[[int], bool] | None = None,
    args: Callable[[int], tuple] = lambda index: (index,),
    max_in_flight_per_actor: int = 2,
    max_restarts: int = 3,
    on_result: Callable[[int, Any, int, int], None] | None = None,
    progress: str = "",
) -> FleetReport:
    """Run ``actor.<method>(*args(index))`` for every shard not yet done, over ``n_actors`` actors.

    ``make_actor(slot)`` builds one actor handle (also to replace a dead one). ``on_result(index,
    result, finished, total)`` is called as shards finish (for telemetry); ``progress``, when given,
    labels a progress bar with ETA on stderr (platform/progress.py) over the shards not yet done.
    At most ``max_in_flight_per_actor`` tasks per actor are submitted and not yet collected. A shard
    whose actor dies is resubmitted on the replacement, up to ``max_restarts`` replacements in all;
    then the error propagates. The fleet's actors are killed when it returns or raises.
    """
    if max_in_flight_per_actor < 1:  # nothing could be submitted: the loop would wait forever
        raise ValueError(
            f"run_fleet({method!r}): max_in_flight_per_actor is {max_in_flight_per_actor}, not >= 1"
        )
    report = FleetReport()
    todo = []
    for index in shards:
        (report.skipped if is_done is not None and is_done(index) else todo).append(index)
    total, finished = len(todo), 0
    if not todo:
        return report
    # an actor the cluster cannot place would hold its shards forever: no more actors than CPUs
    cpus = int(ray.cluster_resources().get("CPU", n_actors))
    if n_actors > cpus:
        log.warning("%d actors asked for, the cluster has %d CPUs: using %d", n_actors, cpus, max(1, cpus))
    actors = {slot: make_actor(slot) for slot in range(max(1, min(n_actors, cpus, len(todo))))}
    in_flight: dict[Any, tuple[int, int]] = {}  # ref → (shard, actor slot)
    load = dict.fromkeys(actors, 0)
    queue = list(reversed(todo))
    bar = Progress(total, progress, "shards") if progress else None

    def submit(index: int) -> None:
        slot = min(load, key=load.get)
        ref = getattr(actors[slot], method).remote(*args(index))
        in_flight[ref] = (index, slot)
        load[slot] += 1
        report.peak_in_flight = max(report.peak_in_flight, len(in_flight))

    def replace(slot: int, index: int, err: Exception) -> None:
        """Actor ``slot`` died on shard ``index``: requeue it and every other shard still on that
        actor (they fail too), on a fresh actor in the same slot."""
        report.restarts += 1
        log.warning("actor %d died on shard %d (%s); replacing it", slot, index, type(err).__name__)
        queue.append(index)
        queue.extend(in_flight.pop(r)[0] for r in [r for r, (_, s) in in_flight.items() if s == slot])
        load[slot] = 0
        ray.kill(actors[slot], no_restart=True)
        actors[slot] = make_actor(slot)

    try:
        while queue or in_flight:
            while queue and len(in_flight) < max_in_flight_per_actor * len(actors):
                submit(queue.pop())
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            ref = ready[0]
            index, slot = in_flight.pop(ref)
            load[slot] -= 1
            try:
                result = ray.get(ref)
            except DEAD as err:
                if report.restarts >= max_restarts:
                    raise
                replace(slot, index, err)
                continue
            report.results[index] = result
            finished += 1
            if on_result is not None:
                on_result(index, result, finished, total)
            if bar is not None:
                bar.update()
    finally:
        if bar is not None:
            bar.close()
        for actor in actors.values():
            ray.kill(actor, no_restart=True)
    return report
