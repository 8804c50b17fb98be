"""Scenarios shipped with the package (the seed's figures, SPEC section 11) and the
loader for a user's own file (TOML or JSON)."""

from __future__ import annotations

import json
import tomllib
from importlib import resources
from pathlib import Path

from pydantic import ValidationError

from schemas.scenario import Scenario

__all__ = ["ScenarioError", "list_scenarios", "load_scenario"]


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file and the field."""


def list_scenarios() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files(__name__).iterdir() if p.name.endswith(".toml"))


def _parse(text: str, where: str, suffix: str) -> dict:
    try:
        if suffix == ".json":
            data = json.loads(text)
        else:
            data = tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
        raise ScenarioError(f"{where}: not valid {suffix.lstrip('.').upper() or 'TOML'}: {e}") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{where}: a scenario must be a table/object at the top level")
    return data


def _validate(data: dict, where: str) -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as e:
        lines = []
        for err in e.errors():
            loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
            lines.append(f"  {loc}: {err['msg']}")
        raise ScenarioError(f"{where}: invalid scenario\n" + "\n".join(lines)) from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name (``paper-fig15``) or a user's file by path."""
    name = str(name_or_path)
    if name in list_scenarios():
        text = resources.files(__name__).joinpath(name + ".toml").read_text()
        data = _parse(text, f"scenario {name}", ".toml")
        data.setdefault("name", name)
        return _validate(data, f"scenario {name}")
    path = Path(name)
    if not path.exists():
        raise ScenarioError(f"no scenario named {name!r} and no such file; shipped: {', '.join(list_scenarios())}")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{path}: cannot read: {e}") from None
    data = _parse(text, str(path), path.suffix.lower())
    data.setdefault("name", path.stem)
    return _validate(data, str(path))
