"""Planner presets: one TOML file per agent in the top-level ``planners/`` folder (see its README)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from ditree_gym._resources import data_dir


class PresetError(ValueError):
    """A preset file that is missing or malformed."""


def presets_dir() -> Path:
    return data_dir("planners")


def list_presets(folder: Path | None = None) -> list[str]:
    """Names of the available presets (file stems), sorted."""
    return sorted(p.stem for p in (folder or presets_dir()).glob("*.toml"))


def load_preset(name: str, folder: Path | None = None) -> dict:
    """The preset ``name`` as ``{"agent": str, "description": str, "params": dict}``.

    Raises :class:`PresetError` naming the problem: unknown name (listing the known ones), invalid
    TOML, an ``agent`` field that differs from the file name, or a missing ``params`` table.
    """
    folder = folder or presets_dir()
    path = folder / f"{name}.toml"
    if not path.is_file():
        known = ", ".join(list_presets(folder)) or "none"
        raise PresetError(f"no planner preset {name!r} in {folder} (known: {known})")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise PresetError(f"preset {path} is not valid TOML: {err}") from None
    if data.get("agent") != name:
        raise PresetError(f"preset {path}: field 'agent' must be {name!r} (the file name), got {data.get('agent')!r}")
    if not isinstance(data.get("params"), dict):
        raise PresetError(f"preset {path}: missing the [params] table")
    unknown = set(data) - {"agent", "description", "params"}
    if unknown:
        raise PresetError(f"preset {path}: unknown top-level keys {sorted(unknown)}; parameters go under [params]")
    return {"agent": name, "description": str(data.get("description", "")), "params": dict(data["params"])}
