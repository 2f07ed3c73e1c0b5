"""Robot descriptions shipped with closedchain (its own designs, under its MIT licence; see README.md here).

``cc6``: a UR-like six-joint arm, base link ``base_link``, grasp link ``tool0``.
"""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).parent


def names() -> list[str]:
    """The names of the shipped robots."""
    return sorted(p.stem for p in _HERE.glob("*.urdf"))


def path(name: str) -> Path:
    """The URDF file of the shipped robot ``name`` (e.g. ``"cc6"``)."""
    file = _HERE / f"{name}.urdf"
    if not file.is_file():
        raise ValueError(f"no shipped robot {name!r}; shipped: {names()}")
    return file
