"""The files that ship with the package: the Inspire hand URDF and gesture catalogue, the demo
checkpoint and the sample scenes.

In the repository they live in its top-level folders (``urdf/``, ``checkpoints/demo/``,
``sample_scenes/``, each with an ``__init__.py`` that makes it a package); pyproject.toml maps
them to ``gaafdex_core.assets.urdf``, ``…checkpoints`` and ``…sample_scenes``, which the
wheel carries with their files as package data. An editable install and a wheel find them
the same way, through ``importlib.resources``.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from gaafdex_core.errors import InputError


def asset_dir(name: str) -> Path:
    """The folder of the shipped asset package ``gaafdex_core.assets.<name>``."""
    try:
        folder = Path(str(resources.files(f"{__name__}.{name}")))
    except ModuleNotFoundError:
        folder = None
    if folder is None or not folder.is_dir():
        raise InputError(None, name, f"the package data {__name__}.{name} (reinstall "
                         "gaafdex-review: the install is incomplete)", "not found")
    return folder


def urdf_dir() -> Path:
    """The Inspire hand URDF and the gesture catalogue."""
    return asset_dir("urdf")


def demo_checkpoint() -> Path:
    """The stem of the demo checkpoint (``.json`` + ``.safetensors``)."""
    return asset_dir("checkpoints") / "gaafdex_demo"


def sample_scenes_dir() -> Path:
    """The bundled RGB-D sample scenes (one capture folder each)."""
    return asset_dir("sample_scenes")
