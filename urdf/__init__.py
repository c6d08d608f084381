"""Package data (gaafdex_core.assets.urdf): the Inspire hand URDF and the gesture catalogue."""
