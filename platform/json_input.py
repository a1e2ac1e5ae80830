"""Reading a dataset's JSON file with errors that name it (the VisDial and IM-Dial readers)."""

from __future__ import annotations

import json
from pathlib import Path

from ela.platform.store import read_bytes


def read_json(path: Path, error: type[Exception]) -> object:
    """The JSON document at ``path``; ``error`` naming the file if it is missing, not UTF-8 or not JSON."""
    try:
        return json.loads(read_bytes(path).decode("utf-8"))
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except UnicodeDecodeError as err:
        raise error(f"{path}: not UTF-8 text (byte {err.start}: {err.reason})") from None
    except json.JSONDecodeError as err:
        raise error(f"{path}: not valid JSON: {err}") from None
