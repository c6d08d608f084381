"""GAAF-Dex review app (import name ``gaafdex_app``): viser views over the core library.

The app holds no maths of its own: every value it shows comes from ``gaafdex_core``.
"""
