"""Generate the paraphrase table (``sim/cliprt/data/paraphrases.yaml``) from templates; run once, commit
the data.

``python -m ela.sim.cliprt.paraphrase_gen [--seed 0] [--per-action 18] [--out PATH]``

Each of the 50 Fig. 5.3 actions gets sentences built from verb-direction templates and amounts a person
would use (numbers with cm, mm, m or degrees; "a tiny bit", "a lot"...; polite openings), drawn round-robin
over the templates so that every sentence shape appears. A sentence is kept only when the RuleTranslator
reads it back exactly to the action's delta, without a warning.
"""

from __future__ import annotations

import argparse
import random
import warnings

from ela.sim.cliprt.paraphrases import DEFAULT_PATH, ParaphraseEntry, Paraphrases
from ela.sim.cliprt.translate import RuleTranslator, UntranslatedPhraseWarning

LENGTH_STEPS_M = (0.01, 0.05, 0.1, 0.2)  # the vocabulary's translation steps
ANGLE_STEPS_DEG = (5.0, 15.0, 45.0, 90.0)  # the vocabulary's rotation steps

FIG_5_3 = (
    [f"move arm back by {c}cm" for c in (20, 10, 5, 1)]
    + [f"move arm forward by {c}cm" for c in (1, 5, 10, 20)]
    + [f"move arm to the right by {c}cm" for c in (20, 10, 5, 1)]
    + [f"move arm to the left by {c}cm" for c in (1, 5, 10, 20)]
    + [f"lower arm by {c}cm" for c in (20, 10, 5, 1)]
    + [f"raise arm up by {c}cm" for c in (1, 5, 10, 20)]
    + [f"roll arm {d} degrees counterclockwise" for d in (90, 45, 15, 5)]
    + [f"roll arm {d} degrees clockwise" for d in (5, 15, 45, 90)]
    + [f"tilt arm up {d} degrees" for d in (90, 45, 15, 5)]
    + [f"tilt arm down {d} degrees" for d in (5, 15, 45, 90)]
    + [f"yaw arm {d} degrees counterclockwise" for d in (90, 45, 15, 5)]
    + [f"yaw arm {d} degrees clockwise" for d in (5, 15, 45, 90)]
    + ["close gripper", "open gripper"]
)
"""The 50 supervisions of Fig. 5.3, ids 0-49 in the figure's order."""

# (axis, sign) of the first half of each block of 8 actions (-big..-small, then +small..+big).
_BLOCKS = [(0, -1), (1, -1), (2, -1), (3, -1), (4, -1), (5, -1)]
_STEP_ORDER = (3, 2, 1, 0, 0, 1, 2, 3)  # magnitude step of the 8 actions of a block


def _lines(text: str) -> list[str]:
    return [line.strip() for line in text.strip().splitlines() if line.strip()]


# fmt: off
# Per step: (numeric amounts, word amounts; "" = plain, which reads as the third step).
_LENGTH_AMOUNTS = [
    (["1 cm", "1cm", "one centimetre", "a centimeter", "10 mm", "ten millimetres", "0.01 m"],
     ["a tiny bit", "just a tiny bit", "a tad", "slightly", "a hair", "ever so slightly", "a smidge"]),
    (["5 cm", "5cm", "five centimetres", "five centimeters", "50 mm", "0.05 m"],
     ["a bit", "a little", "a little bit", "somewhat", "a small amount"]),
    (["10 cm", "10cm", "ten centimetres", "ten centimeters", "100 mm", "0.1 m"], [""]),
    (["20 cm", "20cm", "twenty centimetres", "twenty centimeters", "200 mm", "0.2 m"],
     ["a lot", "a long way", "a great deal", "quite a lot"]),
]
_ANGLE_AMOUNTS = [
    (["5 degrees", "5°", "five degrees", "5 deg"], ["a tiny bit", "slightly", "just a touch", "a hair"]),
    (["15 degrees", "15°", "fifteen degrees", "15 deg"], ["a bit", "a little", "a little bit"]),
    (["45 degrees", "45°", "forty-five degrees", "forty five degrees", "45 deg"], [""]),
    (["90 degrees", "90°", "ninety degrees", "a quarter turn", "90 deg"], ["a lot", "quite a lot"]),
]
# Per (axis, sign): templates; {n} takes a numeric amount, {w} a word amount.
_TEMPLATES = {
    (0, 1): _lines("""
        move the arm forward {n}
        go forward {n}
        push the gripper forward {n}
        move ahead {n}
        move the arm away from me {n}
        bring the end effector forward {n}
        forward {n}
        move forward {w}
        go forward {w}
        move the gripper away from me {w}
        slide ahead {w}"""),
    (0, -1): _lines("""
        move the arm back {n}
        pull the arm back {n}
        move backwards {n}
        bring the arm toward me {n}
        come back {n}
        move the gripper closer to me {n}
        go backward {n}
        pull back {w}
        move back {w}
        bring it closer to me {w}
        shift backwards {w}"""),
    (1, 1): _lines("""
        move left {n}
        go left {n}
        shift the arm to the left {n}
        slide the gripper left {n}
        move the arm leftwards {n}
        move {n} to the left
        nudge the arm left {n}
        move to the left {w}
        go left {w}
        shift left {w}
        slide the arm to the left {w}"""),
    (1, -1): _lines("""
        move right {n}
        go right {n}
        shift the arm to the right {n}
        slide the gripper right {n}
        move the arm rightwards {n}
        move {n} to the right
        nudge the arm right {n}
        move to the right {w}
        go right {w}
        shift right {w}
        slide the arm to the right {w}"""),
    (2, 1): _lines("""
        raise the arm {n}
        lift the gripper {n}
        go up {n}
        move up {n}
        bring the arm up {n}
        move the end effector upwards {n}
        lift it up {n}
        raise the arm {w}
        go up {w}
        lift the gripper {w}
        {w} higher"""),
    (2, -1): _lines("""
        lower the arm {n}
        move down {n}
        go down {n}
        drop the gripper {n}
        bring the arm down {n}
        descend {n}
        move the end effector downwards {n}
        lower the gripper {w}
        go down {w}
        move down {w}
        {w} lower"""),
    (3, -1): _lines("""
        roll the arm {n} counterclockwise
        roll {n} counter-clockwise
        roll the gripper anticlockwise {n}
        roll the end effector to the right {n}
        roll right {n}
        roll the wrist counterclockwise {n}
        roll to the right {w}
        roll the arm counterclockwise {w}
        roll right {w}"""),
    (3, 1): _lines("""
        roll the arm {n} clockwise
        roll {n} clockwise
        roll the gripper clockwise {n}
        roll the end effector to the left {n}
        roll left {n}
        roll the wrist clockwise {n}
        roll to the left {w}
        roll the arm clockwise {w}
        roll left {w}"""),
    (4, -1): _lines("""
        tilt the arm up {n}
        tilt the gripper upward {n}
        pitch up {n}
        pitch the end effector up {n}
        tip the gripper up {n}
        tilt upwards {n}
        tilt up {w}
        pitch the arm up {w}
        tip the gripper upwards {w}"""),
    (4, 1): _lines("""
        tilt the arm down {n}
        tilt the gripper downward {n}
        pitch down {n}
        pitch the end effector down {n}
        tip the gripper down {n}
        tilt downwards {n}
        tilt down {w}
        pitch the arm down {w}
        tip the gripper downwards {w}"""),
    (5, -1): _lines("""
        yaw the arm {n} counterclockwise
        yaw left {n}
        swivel the arm left {n}
        turn the arm left {n}
        yaw anticlockwise {n}
        swivel counter-clockwise {n}
        turn left {w}
        yaw the arm left {w}
        swivel to the left {w}"""),
    (5, 1): _lines("""
        yaw the arm {n} clockwise
        yaw right {n}
        swivel the arm right {n}
        turn the arm right {n}
        yaw clockwise {n}
        swivel clockwise {n}
        turn right {w}
        yaw the arm right {w}
        swivel to the right {w}"""),
}
_GRIPPER_PHRASES = {
    0.0: ["close the gripper", "close it", "shut the gripper", "grasp it", "grab it", "grip the object",
          "close your fingers", "squeeze the gripper shut", "pinch it", "grasp the object", "close the claw",
          "grab the object now", "clamp down on it", "shut the fingers", "close the hand", "grip it tight",
          "please close the gripper", "close the gripper now", "okay, grab it", "clench the gripper"],
    1.0: ["open the gripper", "open it", "release it", "release the object", "let go", "let go of it",
          "open your fingers", "open the claw", "open the hand", "unclamp the gripper", "release your grip",
          "open up the gripper", "let go of the object", "please open the gripper", "open the fingers wide",
          "release", "open the gripper now", "okay, let go", "release the gripper"],
}
_POLITE = ["{}", "{}", "please {}", "could you {}", "now {}", "okay, {}", "{} please", "can you {}"]
_BY_OK = ("one", "five", "ten", "fifteen", "twenty", "forty", "ninety")  # spelled amounts that take "by"
# fmt: on


def action_table() -> list[tuple[str, tuple[float, ...], float | None, tuple[int, int] | None, int]]:
    """(text, arm delta, gripper, (axis, sign) or None, step) of the 50 Fig. 5.3 actions in their order."""
    table = []
    for block, (axis, first_sign) in enumerate(_BLOCKS):
        for j, step in enumerate(_STEP_ORDER):
            sign = first_sign if j < 4 else -first_sign
            arm = [0.0] * 6
            arm[axis] = sign * (LENGTH_STEPS_M if axis < 3 else ANGLE_STEPS_DEG)[step]
            table.append((FIG_5_3[block * 8 + j], tuple(arm), None, (axis, sign), step))
    table.append((FIG_5_3[48], (0.0,) * 6, 0.0, None, 0))
    table.append((FIG_5_3[49], (0.0,) * 6, 1.0, None, 0))
    return table


def candidates(axis_sign: tuple[int, int] | None, step: int, gripper: float | None) -> list[list[str]]:
    """The sentences the templates make for one action, one group per template."""
    if axis_sign is None:
        return [[p] for p in _GRIPPER_PHRASES[gripper]]
    numeric, words = (_LENGTH_AMOUNTS if axis_sign[0] < 3 else _ANGLE_AMOUNTS)[step]
    groups = []
    for template in _TEMPLATES[axis_sign]:
        if "nudge" in template and step > 1:
            continue  # nobody nudges an arm 10 cm
        group = []
        if "{n}" in template:
            for amount in numeric:
                group.append(template.replace("{n}", amount))
                if amount[0].isdigit() or amount.split()[0] in _BY_OK:
                    group.append(template.replace("{n}", "by " + amount))
        else:
            group += [" ".join(template.replace("{w}", w).split()) for w in words]
        groups.append(group)
    return groups


def _reads_back(rules: RuleTranslator, phrase: str, arm: tuple[float, ...], gripper: float | None) -> bool:
    with warnings.catch_warnings():
        warnings.simplefilter("error", UntranslatedPhraseWarning)
        try:
            got = rules.translate_full(phrase)
        except UntranslatedPhraseWarning:
            return False
    return got.command == (*arm, 0.0) and got.gripper == gripper


def generate(seed: int = 0, per_action: int = 18) -> Paraphrases:
    """``per_action`` distinct paraphrases per action that the RuleTranslator reads back exactly."""
    rules, rng = RuleTranslator(), random.Random(seed)
    entries = {}
    for aid, (text, arm, gripper, axis_sign, step) in enumerate(action_table()):
        groups = candidates(axis_sign, step, gripper)
        for group in groups:
            rng.shuffle(group)
        rng.shuffle(groups)
        chosen: list[str] = []
        for rank in range(max(len(g) for g in groups)):  # round-robin over the templates
            for group in groups:
                if rank >= len(group) or len(chosen) == per_action:
                    continue
                phrase = group[rank]
                if axis_sign is not None and not phrase.endswith(("higher", "lower")):
                    phrase = rng.choice(_POLITE).format(phrase)
                if phrase != text and phrase not in chosen and _reads_back(rules, phrase, arm, gripper):
                    chosen.append(phrase)
        if len(chosen) < per_action:
            raise RuntimeError(f"action {aid} ({text!r}): only {len(chosen)} paraphrases read back correctly")
        entries[aid] = ParaphraseEntry(aid, text, arm, gripper, tuple(chosen))
    return Paraphrases(entries)


def main(argv: list[str] | None = None) -> int:
    """Generate the table and write it (``--out``, default ``sim/cliprt/data/paraphrases.yaml``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="sampling seed")
    parser.add_argument("--per-action", type=int, default=18, help="paraphrases per action")
    parser.add_argument("--out", default=str(DEFAULT_PATH), help="output YAML path")
    args = parser.parse_args(argv)
    table = generate(args.seed, args.per_action)
    table.write(args.out)
    print(f"wrote {table.total} paraphrases of {len(table)} actions to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
