"""How the sampler turns a map into candidates: its settings, apart from the sampler's OpenCV and geometry, so
that a command line can show their defaults without importing them."""

from __future__ import annotations

from dataclasses import dataclass

NEAR_SCALE = 0.05
"""Metres: the nearness weight's scale (see `sampler.sample_candidates`); chosen on held-out tasks."""


@dataclass(frozen=True)
class SamplerSettings:
    """How `sampler.draw_placements` turns a map into candidates (see `sampler.sample_candidates`)."""

    count: int = 40
    """Pixels drawn from the map before the exact reach check."""
    sharpness: float = 3.0
    """Sampling weight = heatmap ** sharpness: prefer the clearest spots."""
    near_scale: float | None = NEAR_SCALE
    """Metres: weight x exp(-distance to the reference / near_scale), and the directions kept within
    `OracleConfig.far_gap` of the reference (None: the map alone)."""
    best_first: bool = True
