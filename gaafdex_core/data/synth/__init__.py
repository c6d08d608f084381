"""Synthetic FAH-style data with known ground truth: procedural tools, renders, datasets."""
