"""Language teleoperation through a large language model behind an OpenAI-compatible endpoint (§5.3.3).

``LLMTranslator`` sends the Fig. 5.4 prompt verbatim, with ``{supervision}`` filled in, to
``POST <base_url>/chat/completions`` and reads the 7-element command from the answer. The answer is
checked against the prompt's rules (seven finite numbers; |dx|, |dy|, |dz| <= 0.5 m; angles in
[-90, 90] deg); anything else raises an ``LLMTranslationError`` that carries the raw answer, and falls
back to the ``RuleTranslator`` only when the config says so. The gripper's open/close is not in the
7-vector (Fig. 5.4, example 9), so ``translate_full`` reads it with the rules.
"""

from __future__ import annotations

import json
import math
import os
import re
import urllib.error
import urllib.request
import warnings
from dataclasses import dataclass

from ela.platform.checks import above, at_least
from ela.sim.cliprt.translate import COMMAND_LEN, MAX_ANGLE_DEG, RuleTranslator, Translation

# The text prompt for language-based teleoperation, Figure 5.4 of the dissertation, verbatim.
TELEOP_PROMPT = """\
You are a generalist agent who can control a physical robot arm with a two-finger gripper, given natural language supervision from humans. Please return the desired output by referring to the following explanation.

TASK DESCRIPTION:

The task you should perform is to translate the natural language supervision from humans into the corresponding robot end effector command. Language supervision entails diverse actions: (1) displacing the end effector's 3D Cartesian coordinates or poses and (2) directly rotating the gripper.

OUTPUT FORMAT:

You should output the end effector command, which is a list of length seven. The first six elements correspond to the standard end effector commands. Specifically, the first three elements of the command represent delta Cartesian coordinates of the end effector (i.e., modified x, y, and z coordinates), and the next three correspond to the orientation of the end effector (i.e., modified roll, pitch, and yaw). In addition to the list of length six, we define the last element of the end effector command as the robotic arm's last joint angles to directly rotate gripper. Please note that you should output the list of length seven without detailed explanation.

ENVIRONMENT SETUP:

The physical robot arm is standing on the table, and the gripper is mounted at the end of the robotic arm. The 3D Cartesian coordinate system of the environment is as follows:

1. The x-axis is in the depth direction, increasing away from you.
2. The y-axis is in the horizontal direction, increasing to the left.
3. The z-axis is in the vertical direction, increasing upwards.

RULES:

Please note that the following rules when predicting the end effector command:

1. The units for the Cartesian coordinate system are meters.
2. The units for the roll, pitch, and yaw are degrees, from -90 to 90 degrees.
3. The joint angles of the gripper also ranges from -90 to 90 degrees.
4. Positive rotation values represent clockwise rotation, and negative rotation values represent counterclockwise rotation.
5. The end effector gripper has two fingers, and the fingers are opened and pointing downward in the initial state (i.e., parallel to the z-axis). You should predict the delta roll, pitch, and yaw based on the initial orientation.
6. If the natural language supervision does not seem relevant to the end effector commands, you should output a list of zero values.

EXAMPLE:

Here are a few examples for natural language supervision and the end effector command:

1. move to the right: [0.0, -0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
2. move forward a bit: [0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
3. lower arm a tiny bit: [0.0, 0.0, -0.01, 0.0, 0.0, 0.0, 0.0]
4. raise arm up a lot: [0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0]
5. roll arm to the left a bit: [0.0, 0.0, 0.0, 15.0, 0.0, 0.0, 0.0]
6. tilt end effector up a lot: [0.0, 0.0, 0.0, 0.0, -90.0, 0.0, 0.0]
7. yaw arm to the left a tiny bit: [0.0, 0.0, 0.0, 0.0, 0.0, -5.0, 0.0]
8. rotate gripper 45 degrees clockwise: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 45.0]
9. close the gripper : [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0].

Based on the description above, please infer the end effector command for the natural language supervision, {supervision}."""  # noqa: E501

MAX_TRANSLATION_M = 0.5  # |dx|, |dy|, |dz| above this is not a teleoperation step


class LLMTranslationError(RuntimeError):
    """The endpoint could not give a usable command; ``raw`` holds its answer (or the error text)."""

    def __init__(self, message: str, raw: str = "") -> None:
        super().__init__(message)
        self.raw = raw


class LLMRequestError(LLMTranslationError):
    """The request failed: a timeout, a refused connection or an HTTP error status (``status``)."""

    def __init__(self, message: str, raw: str = "", status: int | None = None) -> None:
        super().__init__(message, raw)
        self.status = status


class LLMAnswerError(LLMTranslationError):
    """The answer came but is not seven numbers within the prompt's ranges."""


class LLMFallbackWarning(UserWarning):
    """The LLM failed and the rule translator answered instead (``fallback_to_rules``)."""


@dataclass
class LLMTranslatorConfig:
    """Where the chat model lives and how to treat its failures."""

    base_url: str = "http://127.0.0.1:8000/v1"  # OpenAI-compatible root; <base_url>/chat/completions
    model: str = "gpt-4o-mini"  # the "model" field of the request
    api_key_env: str = "OPENAI_API_KEY"  # environment variable holding the key; unset = no header
    timeout_s: float = above(0, default=30.0)  # seconds for the whole request (connect + answer)
    fallback_to_rules: bool = False  # on any failure, warn and use RuleTranslator instead of raising
    # sampling temperature sent with the request (0 = deterministic)
    temperature: float = at_least(0, default=0.0)
    max_tokens: int = at_least(1, default=64)  # answer length cap, tokens; seven numbers need about 40


def fill_prompt(supervision: str) -> str:
    """The Fig. 5.4 prompt with ``{supervision}`` replaced by ``supervision``."""
    return TELEOP_PROMPT.replace("{supervision}", supervision)


def parse_command(answer: str) -> tuple[float, ...]:
    """The 7-element command in a model's answer text, checked against the prompt's units and ranges.

    Takes the first ``[...]`` list in ``answer``; raises ``LLMAnswerError`` (with the raw answer) when
    there is none, it is not seven finite numbers, a position exceeds 0.5 m or an angle is outside
    [-90, 90] degrees.
    """
    match = re.search(r"\[([^\[\]]*)\]", answer)
    if match is None:
        raise LLMAnswerError(f"no [...] list in the answer {answer!r}; expected seven numbers", answer)
    try:
        values = [float(v) for v in match.group(1).split(",") if v.strip()]
    except ValueError:
        msg = f"the list {match.group(0)!r} holds a non-number; answer {answer!r}"
        raise LLMAnswerError(msg, answer) from None
    if len(values) != COMMAND_LEN:
        raise LLMAnswerError(f"the list {match.group(0)!r} has {len(values)} numbers, expected 7", answer)
    names = ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "dwrist"]
    for i, (name, v) in enumerate(zip(names, values, strict=True)):
        limit, unit = (MAX_TRANSLATION_M, "m") if i < 3 else (MAX_ANGLE_DEG, "deg")
        if not math.isfinite(v) or abs(v) > limit:
            msg = f"{name}={v} is outside [-{limit}, {limit}] {unit}; answer {answer!r}"
            raise LLMAnswerError(msg, answer)
    return tuple(values)


class LLMTranslator:
    """Translate supervision with a chat model (Fig. 5.4 prompt); ``translate`` gives the 7 numbers."""

    def __init__(self, config: LLMTranslatorConfig | None = None) -> None:
        self.config = config or LLMTranslatorConfig()
        self.rules = RuleTranslator()

    def translate(self, text: str) -> list[float]:
        """The 7 numbers of Fig. 5.4 for ``text`` (m, m, m, deg, deg, deg, deg)."""
        return list(self.translate_full(text).command)

    def translate_full(self, text: str) -> Translation:
        """The model's command, with the gripper intent read by the rules (it is not in the 7-vector).

        Raises ``LLMTranslationError`` on a failed request or a bad answer, unless
        ``config.fallback_to_rules``, which warns and returns the rule translation instead.
        """
        try:
            command = parse_command(self.ask(text))
        except LLMTranslationError as err:
            if not self.config.fallback_to_rules:
                raise
            msg = f"LLM translation of {text!r} failed ({err}); using the rule translator"
            warnings.warn(msg, LLMFallbackWarning, stacklevel=2)
            return self.rules.translate_full(text)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the rules only read the gripper here
            gripper = self.rules.translate_full(text).gripper
        return Translation(command, gripper, [])

    def ask(self, text: str) -> str:
        """POST the filled prompt to ``<base_url>/chat/completions``; the answer's message content."""
        cfg = self.config
        if not cfg.base_url.startswith(("http://", "https://")):
            raise ValueError(f"LLMTranslatorConfig.base_url={cfg.base_url!r}: expected an http(s):// URL")
        url = cfg.base_url.rstrip("/") + "/chat/completions"
        body = {
            "model": cfg.model,
            "messages": [{"role": "user", "content": fill_prompt(text)}],
            "temperature": cfg.temperature,
            "max_tokens": cfg.max_tokens,
        }
        headers = {"Content-Type": "application/json"}
        key = os.environ.get(cfg.api_key_env, "") if cfg.api_key_env else ""
        if key:
            headers["Authorization"] = f"Bearer {key}"
        request = urllib.request.Request(url, data=json.dumps(body).encode(), headers=headers, method="POST")
        try:
            with urllib.request.urlopen(request, timeout=cfg.timeout_s) as response:
                raw = response.read().decode("utf-8", errors="replace")
        except urllib.error.HTTPError as err:
            detail = err.read().decode("utf-8", errors="replace")
            msg = f"POST {url} answered HTTP {err.code}: {detail[:500]}"
            raise LLMRequestError(msg, detail, err.code) from err
        except TimeoutError as err:
            raise LLMRequestError(f"POST {url} gave no answer within {cfg.timeout_s} s", str(err)) from err
        except urllib.error.URLError as err:
            if isinstance(err.reason, TimeoutError):
                msg = f"POST {url} gave no answer within {cfg.timeout_s} s"
                raise LLMRequestError(msg, str(err)) from err
            raise LLMRequestError(f"POST {url} failed: {err.reason}", str(err)) from err
        return _message_content(raw, url)


def _message_content(raw: str, url: str) -> str:
    """``choices[0].message.content`` of a chat-completions response body."""
    try:
        content = json.loads(raw)["choices"][0]["message"]["content"]
    except (ValueError, KeyError, IndexError, TypeError):
        raise LLMAnswerError(
            f"{url} returned a body without choices[0].message.content: {raw[:500]!r}", raw
        ) from None
    if not isinstance(content, str):
        raise LLMAnswerError(f"{url} returned a non-text message content: {content!r}", raw)
    return content


TRANSLATORS = ("rules", "llm")  # the kinds make_translator knows


def make_translator(
    kind: str = "rules", llm: LLMTranslatorConfig | None = None
) -> RuleTranslator | LLMTranslator:
    """The translator called ``kind``: "rules" (offline) or "llm" (an LLMTranslator configured by ``llm``)."""
    if kind == "rules":
        return RuleTranslator()
    if kind == "llm":
        return LLMTranslator(llm)
    raise ValueError(f"translator kind={kind!r}: expected one of {list(TRANSLATORS)}")
