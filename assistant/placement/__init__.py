"""Placement: heatmap providers and the sampler that turns a heatmap into reachable, free targets."""
