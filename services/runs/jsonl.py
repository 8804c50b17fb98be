"""The reader of a run folder's JSON-lines files (trajectory.jsonl, decisions.jsonl,
rules.jsonl, rulebase.jsonl, events.jsonl; services.runs.run_folder writes them), for
every reader of a run: the view, explain, the plots, the open loop. A leaf module, so
that none of them imports the writer."""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["read_jsonl"]


def read_jsonl(path, missing_ok: bool = True, error: type[ValueError] = ValueError) -> list[dict]:
    """The records of one of a run folder's JSON-lines files, blank lines skipped. A
    missing file is no records (``missing_ok``) or FileNotFoundError; a line that is not
    JSON raises ``error`` (a ValueError: the caller's own, e.g. the view's) naming the
    file and the line."""
    path = Path(path)
    if missing_ok and not path.exists():
        return []
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                out.append(json.loads(line))
            except ValueError as e:
                raise error(f"{path}: line {n} is not JSON: {e}") from None
    return out
