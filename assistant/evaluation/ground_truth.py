"""The ground-truth placement distributions live in `assistant.dataset.ground_truth` (the test split
carries them). This name stays only for `assistant/training/oracle_fields.py` until it imports from
there; then this module goes, and with it the import cycle evaluation <-> training
(`tests/test_layers.py`, `KNOWN_CYCLES`)."""

from assistant.dataset.ground_truth import clarity_on_grid, placement_region

__all__ = ["clarity_on_grid", "placement_region"]
