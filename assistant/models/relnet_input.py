"""RelNet's input encoding: a dataset image + two boxes -> the (5, H, W) network input.

Boxes are annotated at the dataset's resolution (320 x 240) and scaled to the network's input
size (`RelNetConfig.width/height`) with `scale_box` (floor of the start, ceil of the end, so a
box never vanishes). Masks come from `assistant.perception.masks` (Gaussian or binary by
variant), so RelNet and Spatial-RelNet see the same attention encoding.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from assistant.models.relnet import IMAGENET_MEAN, IMAGENET_STD, RelNetConfig
from assistant.perception.boxes import Box
from assistant.perception.masks import binary_attention_mask, gaussian_attention_mask

_MEAN = np.array(IMAGENET_MEAN, np.float32).reshape(3, 1, 1)
_STD = np.array(IMAGENET_STD, np.float32).reshape(3, 1, 1)


def scale_box(box: Box, sx: float, sy: float, width: int, height: int) -> Box:
    """The box scaled by (sx, sy) and clipped to width x height, at least one pixel wide and high."""
    u0 = min(max(int(math.floor(box.u0 * sx)), 0), width - 1)
    v0 = min(max(int(math.floor(box.v0 * sy)), 0), height - 1)
    u1 = max(min(int(math.ceil(box.u1 * sx)), width), u0 + 1)
    v1 = max(min(int(math.ceil(box.v1 * sy)), height), v0 + 1)
    return Box(u0, v0, u1, v1)


def resize_rgb(rgb: np.ndarray, config: RelNetConfig) -> np.ndarray:
    """uint8 (H, W, 3) at the network's input size (area interpolation)."""
    if rgb.shape[:2] == (config.height, config.width):
        return rgb
    return cv2.resize(rgb, (config.width, config.height), interpolation=cv2.INTER_AREA)


def attention_mask(box: Box, config: RelNetConfig) -> np.ndarray:
    """(H, W) float32 mask of a box given at input resolution, of the variant's kind.

    The box may reach outside the image (a hallucinated subject near the border): the Gaussian
    is defined everywhere, the binary mask is clipped to the image (all zero if nothing is left).
    """
    if config.spec.mask_kind == "binary":
        clipped = Box(max(box.u0, 0), max(box.v0, 0), min(box.u1, config.width), min(box.v1, config.height))
        if clipped.u0 >= clipped.u1 or clipped.v0 >= clipped.v1:
            return np.zeros((config.height, config.width), np.float32)
        return binary_attention_mask(clipped, config.height, config.width)
    return gaussian_attention_mask(box, config.height, config.width)


def rgb_channels(rgb_small: np.ndarray, config: RelNetConfig) -> np.ndarray:
    """(3, H, W) float32 normalised RGB, or zeros for variants without the image."""
    if not config.spec.uses_image:
        return np.zeros((3, config.height, config.width), np.float32)
    return (rgb_small.transpose(2, 0, 1).astype(np.float32) / 255.0 - _MEAN) / _STD


def encode(rgb_small: np.ndarray, reference: Box, subject: Box, config: RelNetConfig) -> torch.Tensor:
    """(5, H, W) input from an image already at input size and boxes at input resolution."""
    channels = np.concatenate([rgb_channels(rgb_small, config), attention_mask(reference, config)[None],
                               attention_mask(subject, config)[None]], axis=0)
    return torch.from_numpy(np.ascontiguousarray(channels))


def input_boxes(boxes: list[Box], image_width: int, image_height: int, config: RelNetConfig) -> list[Box]:
    """Dataset-resolution boxes -> input-resolution boxes."""
    sx, sy = config.width / image_width, config.height / image_height
    return [scale_box(b, sx, sy, config.width, config.height) for b in boxes]
