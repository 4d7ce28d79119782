"""Evaluation: ground-truth placement distributions and the paper's metrics."""
