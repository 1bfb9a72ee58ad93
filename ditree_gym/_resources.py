"""Where the package's data folders are, installed or in a source checkout.

The repository keeps scenario data in ``envs/`` and planner presets in ``planners/`` at its top
level; a built wheel carries them as ``ditree_gym/_data/envs`` and ``ditree_gym/_data/planners``
(see ``pyproject.toml``). An editable install or a plain checkout has only the top-level copies.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """The data folder ``name`` (``"envs"`` or ``"planners"``), wherever this install keeps it."""
    for candidate in (_PACKAGE_DIR / "_data" / name, _PACKAGE_DIR.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(
        f"ditree_gym data folder {name!r} not found: looked in {_PACKAGE_DIR / '_data' / name} "
        f"(installed wheel) and {_PACKAGE_DIR.parent / name} (source checkout); the install is incomplete"
    )
