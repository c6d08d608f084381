"""Package data (gaafdex_core.assets.checkpoints): the demo checkpoint."""
