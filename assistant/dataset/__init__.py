"""Synthetic datasets: generation in worker processes, the on-disk format, and the reader."""
