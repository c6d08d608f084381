"""GAAF-Dex: functional-finger affordances and Inspire-hand grasps from RGB-D captures."""

from gaafdex_core.errors import InputError

__version__ = "0.1.0"
__all__ = ["InputError", "__version__"]
