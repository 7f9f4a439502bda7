"""Experiment and demo scripts, built only from the public API.

Each module runs as ``python scripts/NAME.py`` and through the console entry
point ``shieldgame NAME`` (see :mod:`shieldgame.scripts.cli`).
"""
