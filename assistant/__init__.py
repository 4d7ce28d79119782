"""Relational placement assistant: "place the mug to the right of the box", done by a simulated arm."""

__version__ = "0.1.0"
