"""Spatial-RelNet's losses: what the frozen teacher says at sampled (or all) pixels.

The teacher. For an (image, reference, subject) the teacher cache holds RelNet's posterior with
the subject implanted at every cell of the stride-8 grid: a (6, Hf, Wf) field whose values belong
to the cell centres ((u + 0.5) * 8 - 0.5, (v + 0.5) * 8 - 0.5). `teacher_targets` upsamples it
bilinearly to the map's resolution (`align_corners=False` puts the cell centres exactly there), so
a pixel between implant positions gets the interpolated posterior.

The paper's loss (`sampled_loss`): per image, sample `samples_per_map` = 20 pixels from each of
the six maps Gamma_j, normalised to a distribution over pixels (sampling is not differentiated:
the maps are detached for it), and minimise sum over sampled (u, v) of
||Gamma(u, v) - f(u, v)||^2, all six channels of Gamma at each sampled pixel against the teacher's
six posteriors there. We average instead of summing (the same up to a constant factor) so the
loss does not scale with the number of samples. `uniform_mix` (default 0, the paper) replaces a
share of each map's samples by uniformly drawn pixels, an exploration knob for ablations.

The Sobel term (our reading of "we apply a Sobel filter on the output probability maps to
propagate the gradient to local neighbourhoods", which the paper does not write as a formula):
`sobel_penalty` = mean over images, channels and pixels of (S_x * Gamma)^2 + (S_y * Gamma)^2 with
the paper's 3x3 kernels (replicate padding, so the border is not an edge). It is added with weight
`sobel_weight`. A sampled pixel's error reaches only that pixel; the penalty couples every pixel to
its 3x3 neighbourhood, so the correction spreads to the surroundings of each sample, and flat
regions are preferred between the samples.

The ablation beyond the paper (`dense_loss`): supervise every pixel with the upsampled field
(distillation of the whole cached field), the same squared error averaged over pixels.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

SOBEL_X = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]])
SOBEL_Y = torch.tensor([[1.0, 2.0, 1.0], [0.0, 0.0, 0.0], [-1.0, -2.0, -1.0]])


def teacher_targets(fields: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(B, 6, Hf, Wf) cell-centre posteriors -> (B, 6, height, width), bilinear."""
    return F.interpolate(fields, size=(height, width), mode="bilinear", align_corners=False)


def sample_pixels(maps: torch.Tensor, samples_per_map: int, generator: torch.Generator | None = None,
                  uniform_mix: float = 0.0) -> torch.Tensor:
    """Flat pixel indices (B, C * samples_per_map) drawn from each map as a distribution.

    Maps are detached; an all-zero map is sampled uniformly.
    """
    b, c, h, w = maps.shape
    weights = maps.detach().reshape(b * c, h * w).clamp_min(0.0) + 1e-12
    weights = weights / weights.sum(dim=1, keepdim=True)
    if uniform_mix > 0:
        weights = (1.0 - uniform_mix) * weights + uniform_mix / (h * w)
    picks = torch.multinomial(weights, samples_per_map, replacement=True, generator=generator)
    return picks.reshape(b, c * samples_per_map)


def sampled_loss(maps: torch.Tensor, targets: torch.Tensor, samples_per_map: int = 20,
                 generator: torch.Generator | None = None, uniform_mix: float = 0.0) -> torch.Tensor:
    """The paper's loss: squared error of all six channels at pixels sampled from each map."""
    b, c, h, w = maps.shape
    picks = sample_pixels(maps, samples_per_map, generator, uniform_mix)  # (B, N)
    index = picks[:, None, :].expand(b, c, picks.shape[1])
    predicted = maps.reshape(b, c, h * w).gather(2, index)
    wanted = targets.reshape(b, c, h * w).gather(2, index)
    return ((predicted - wanted) ** 2).sum(dim=1).mean()


def dense_loss(maps: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Every pixel supervised: squared error summed over channels, averaged over pixels."""
    return ((maps - targets) ** 2).sum(dim=1).mean()


def sobel_penalty(maps: torch.Tensor) -> torch.Tensor:
    """Mean squared Sobel gradient of every map (see the module docstring)."""
    b, c, h, w = maps.shape
    kernels = torch.stack([SOBEL_X, SOBEL_Y])[:, None].to(maps.dtype)  # (2, 1, 3, 3)
    padded = F.pad(maps.reshape(b * c, 1, h, w), (1, 1, 1, 1), mode="replicate")
    gradients = F.conv2d(padded, kernels)
    return (gradients ** 2).sum(dim=1).mean()
