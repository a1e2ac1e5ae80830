"""``ela teleop --task NAME``: language teleoperation by a person at a prompt (§5.3.3).

Each line typed is a supervision ("move arm left by 5cm"); the translator (rules, or an LLM behind an
OpenAI-compatible endpoint) turns it into a 7-D command, the arm moves and the new camera frame is
saved as a PNG (and shown inline in kitty or iTerm2). ``undo`` goes back one step, ``done`` saves the
episode, ``quit`` leaves without saving. The session's telemetry goes to an MCAP file as it happens
(an undo is an event there); ``done`` writes the kept steps as the episode's npz and appends its
record to ``<out>/index.jsonl``, which ``ela.workers.cliprt.collect.load_dataset`` reads.
``--foxglove-port`` also serves the session live to the Foxglove app (3D panel: the arm and objects;
Image panel: the camera).
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import sys
import time
from pathlib import Path

from ela.platform.home import ela_home
from ela.platform.recorder import McapRecorder
from ela.sim.cliprt.llm_translate import LLMTranslatorConfig, make_translator
from ela.sim.env import EnvConfig, TabletopEnv, encode_png
from ela.sim.tasks import TASKS
from ela.workers.cliprt.collect import Episode, episode_npz, episode_record, supervise

HELP = "type a supervision (e.g. 'move arm left by 5cm'), or: undo, done (save), quit (no save), help"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", required=True, choices=sorted(TASKS), help="the task to teleoperate")
    parser.add_argument("--seed", type=int, default=0, help="scene seed")
    parser.add_argument("--translator", choices=["rules", "llm"], default="rules", help="supervision reader")
    parser.add_argument("--llm-base-url", default=LLMTranslatorConfig.base_url, help="OpenAI-compatible root")
    parser.add_argument("--llm-model", default=LLMTranslatorConfig.model, help="the request's model field")
    parser.add_argument(
        "--llm-api-key-env", default=LLMTranslatorConfig.api_key_env, help="env var of the key"
    )
    parser.add_argument("--llm-timeout", type=float, default=LLMTranslatorConfig.timeout_s, help="seconds")
    parser.add_argument("--out", default=None, help="episode folder (default <ELA_HOME>/teleop)")
    parser.add_argument("--image-size", type=int, default=128, help="px of the square camera frames")
    parser.add_argument(
        "--foxglove-port",
        type=int,
        default=None,
        help="also serve the session live to the Foxglove app on ws://127.0.0.1:PORT (0: a free port)",
    )
    parser.add_argument(
        "--inline",
        choices=["auto", "kitty", "iterm", "off"],
        default="auto",
        help="print frames inline with a terminal image protocol",
    )


def inline_protocol(choice: str) -> str | None:
    """ "kitty", "iterm" or None: the inline image protocol to use for ``choice`` ("auto" detects it)."""
    if choice != "auto":
        return None if choice == "off" else choice
    if not sys.stdout.isatty():
        return None
    if os.environ.get("KITTY_WINDOW_ID") or "kitty" in os.environ.get("TERM", ""):
        return "kitty"
    if os.environ.get("TERM_PROGRAM") == "iTerm.app":
        return "iterm"
    return None


def show_inline(png: bytes, protocol: str | None) -> None:
    """Print ``png`` inline with the kitty graphics protocol or iTerm2's inline images (or nothing)."""
    data = base64.b64encode(png).decode()
    if protocol == "kitty":
        chunks = [data[i : i + 4096] for i in range(0, len(data), 4096)] or [""]
        for i, chunk in enumerate(chunks):
            head = "a=T,f=100," if i == 0 else ""
            sys.stdout.write(f"\033_G{head}m={int(i < len(chunks) - 1)};{chunk}\033\\")
        sys.stdout.write("\n")
    elif protocol == "iterm":
        sys.stdout.write(f"\033]1337;File=inline=1;size={len(png)}:{data}\a\n")
    sys.stdout.flush()


def next_episode_id(out: Path) -> int:
    """One more than the largest episode id in ``<out>`` (index records and session MCAPs alike, so a
    quit session's log is never overwritten); 0 for a new folder."""
    ids = [int(p.stem.split("-")[1]) for p in out.glob("episode-*.mcap") if p.stem.split("-")[1].isdigit()]
    index = out / "index.jsonl"
    if index.is_file():
        ids += [json.loads(line)["episode"] for line in index.read_text().splitlines() if line.strip()]
    return max(ids, default=-1) + 1


class Session:
    """One teleoperation episode: the env, the kept steps and the states to undo to."""

    def __init__(self, args: argparse.Namespace, out: Path, episode_id: int, recorder: McapRecorder):
        llm = LLMTranslatorConfig(
            base_url=args.llm_base_url,
            model=args.llm_model,
            api_key_env=args.llm_api_key_env,
            timeout_s=args.llm_timeout,
        )
        self.translator = make_translator(args.translator, llm=llm)
        self.env = TabletopEnv(
            recorder=recorder,
            run_id="teleop",
            worker=f"episode{episode_id}",
            config=EnvConfig(task=args.task, image_size=args.image_size, foxglove_port=args.foxglove_port),
        )
        if self.env.live is not None:
            print(
                f"Foxglove: open ws://127.0.0.1:{self.env.live.port} (Open connection > Foxglove WebSocket)"
            )
        self.out, self.name, self.recorder = out, f"episode-{episode_id:05d}", recorder
        self.episode_id, self.protocol = episode_id, inline_protocol(args.inline)
        self.obs, _ = self.env.reset(seed=args.seed)
        self.episode = Episode(args.task, args.seed, self.obs["instruction"])
        self.states: list[dict] = []  # the state before each kept step
        self.frames = out / self.name
        self.frames.mkdir(parents=True, exist_ok=True)
        self.show()

    def show(self) -> None:
        png = encode_png(self.obs["rgb"])
        path = self.frames / f"step-{len(self.episode.steps):03d}.png"
        path.write_bytes(png)
        print(f"frame: {path}")
        show_inline(png, self.protocol)

    def step(self, text: str) -> None:
        state = self.env.get_state()
        try:
            step, (self.obs, _, terminated, truncated, info) = supervise(
                self.env, self.translator, text, self.obs
            )
        except (ValueError, RuntimeError) as err:  # a bad command or a failed LLM request: nothing applied
            print(f"could not execute {text!r}: {err}")
            return
        self.states.append(state)
        self.episode.steps.append(step)
        self.episode.success = bool(info["success"])
        cmd = ", ".join("None" if v is None else f"{v:g}" for v in step.command)
        print(
            f"step {len(self.episode.steps)}: '{step.action_text}' (action {step.action_id}), command [{cmd}]"
        )
        self.show()
        if terminated:
            print("the task succeeded: type done to save the episode")
        elif truncated:
            print(f"max_steps ({self.env.max_steps}) reached: done saves it as unsuccessful, undo goes back")

    def undo(self) -> None:
        if not self.states:
            print("nothing to undo")
            return
        self.obs, info = self.env.reset_to(self.states.pop())
        self.episode.steps.pop()
        self.episode.success = bool(info["success"])
        # on every sink (the MCAP and the live view), at the log time of the restored state
        self.env.telemetry.emit("episode", {"event": "undo", "steps": len(self.episode.steps)})
        print(f"undone: back at step {len(self.episode.steps)}")
        self.show()

    def save(self) -> dict:
        npz = self.out / f"{self.name}.npz"
        npz.write_bytes(episode_npz(self.episode.steps, self.env.cfg.image_size))
        record = episode_record(
            self.episode, self.episode_id, f"{self.name}.mcap", npz.name, "teleop", self.env.cfg.camera
        )
        with open(self.out / "index.jsonl", "a") as f:
            f.write(json.dumps(record, ensure_ascii=False) + "\n")
        return record


def run(args: argparse.Namespace) -> int:
    out = Path(args.out or Path(ela_home()) / "teleop").resolve()
    out.mkdir(parents=True, exist_ok=True)
    episode_id = next_episode_id(out)
    with McapRecorder(out / f"episode-{episode_id:05d}.mcap") as recorder:
        session = Session(args, out, episode_id, recorder)
        try:
            return _loop(session, out, episode_id)
        finally:
            session.env.close()


def _loop(session: Session, out: Path, episode_id: int) -> int:
    """Read and execute lines until done, quit or the end of input; the exit status."""
    ep = session.episode
    print(f"task {ep.task}, seed {ep.seed}: {ep.instruction}\n{HELP}")
    while True:
        try:
            line = input("> ").strip()
        except EOFError:
            print("\nend of input: leaving without saving")
            return 1
        if not line:
            continue
        if line == "quit":
            print("left without saving")
            return 0
        if line == "help":
            print(HELP)
        elif line == "undo":
            session.undo()
        elif line == "done":
            record = session.save()
            print(
                f"saved episode {episode_id}: {record['steps']} steps, success={record['success']}, "
                f"{out / 'index.jsonl'} ({time.strftime('%H:%M:%S')})"
            )
            return 0
        else:
            session.step(line)
