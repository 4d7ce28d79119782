"""Attention masks on an object's box, the extra input channels of RelNet and Spatial-RelNet.

The paper: a(u, v) = 1 / (sigma sqrt(2 pi)) exp(-1/2 ((1 - d_uv) / sigma)^2), with d_uv "the
distance transform between (u, v) and the bounding box center, based on the L2 norm", sigma = 2.
Read literally (d in pixels) the mask is ~0 everywhere but a ring one pixel from the centre; with
d normalised by the box's half diagonal it peaks on a ring through the box corners and, with
sigma = 2, is nearly flat (0.88 at the centre, 1 at the corners): it would carry almost no
location. The intent is clearly a blob centred on the box, so our default is

    a(u, v) = exp(-1/2 (d_uv / sigma_rel)^2),  d_uv = |(u, v) - centre| / half diagonal,

with sigma_rel = 0.5: 1 at the centre, 0.14 at the box corners, fading outside, so the network sees
where the object is and how large. The paper's constant factor only rescales (the first
convolution absorbs it). `paper_literal=True` computes the formula as printed, with d in half
diagonals and sigma = 2, for comparison.
"""

from __future__ import annotations

import math

import numpy as np

from assistant.perception.boxes import Box


def gaussian_attention_mask(box: Box, height: int, width: int, sigma: float = 0.5, paper_literal: bool = False) -> np.ndarray:
    """Float32 (H, W) Gaussian of the normalised distance to the box centre (see module docstring)."""
    cu, cv = box.center
    half_diagonal = max(math.hypot(box.width, box.height) / 2.0, 1.0)
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    d = np.sqrt((u - cu) ** 2 + (v - cv) ** 2) / half_diagonal
    if paper_literal:
        s = 2.0
        return (np.exp(-0.5 * ((1.0 - d) / s) ** 2) / (s * math.sqrt(2 * math.pi))).astype(np.float32)
    return np.exp(-0.5 * (d / sigma) ** 2).astype(np.float32)


def binary_attention_mask(box: Box, height: int, width: int) -> np.ndarray:
    """Float32 (H, W): 1 inside the box, 0 outside (the ablation of the paper's Table I)."""
    mask = np.zeros((height, width), np.float32)
    mask[box.v0:box.v1, box.u0:box.u1] = 1.0
    return mask
