"""The GAAF-Dex model: backbone, heads and prototypes, features, checkpoints."""
