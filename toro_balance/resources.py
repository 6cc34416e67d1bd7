"""Where the package's data lives: ``models/`` and ``diagrams/``.

In a wheel they are installed inside the package (``toro_balance/_data``); in a source
checkout (editable install) they are the top-level folders of the repository.
"""

from __future__ import annotations

from pathlib import Path

from pydrake.multibody.parsing import PackageMap

_PKG = Path(__file__).resolve().parent


def _find(name: str) -> Path:
    for candidate in (_PKG / "_data" / name, _PKG.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"toro_balance data folder '{name}' is missing from the install")


def models_dir() -> Path:
    """The folder holding ``package.xml`` of the ``toro_balance`` ROS-style package."""
    return _find("models")


def diagrams_dir() -> Path:
    return _find("diagrams")


def register_package(package_map: PackageMap) -> None:
    """Make ``package://toro_balance/...`` URIs resolve (idempotent)."""
    if not package_map.Contains("toro_balance"):
        package_map.Add("toro_balance", str(models_dir()))


TORO_URL = "package://toro_balance/toro/toro.sdf"


def scenario_names() -> list[str]:
    return sorted(p.stem for p in diagrams_dir().glob("*.yaml"))


def scenario_path(name_or_file: str) -> Path:
    """A scenario name from ``diagrams/`` or a path to a YAML file."""
    p = Path(name_or_file)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    candidate = diagrams_dir() / f"{name_or_file}.yaml"
    if candidate.exists():
        return candidate
    names = ", ".join(scenario_names())
    raise LookupError(f"unknown scenario '{name_or_file}' (known: {names})")
