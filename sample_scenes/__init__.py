"""Package data (gaafdex_core.assets.sample_scenes): the bundled RGB-D sample scenes."""
