"""RelNet's choices: Table I's input variants, backbones, optimizers (torch-free, so the CLI lists them cheaply)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class VariantSpec:
    """How a Table I variant encodes its input."""

    mask_kind: str  # "gaussian" or "binary"
    uses_image: bool
    label: str  # row name in the Table I layout


VARIANTS: dict[str, VariantSpec] = {
    "masks_only": VariantSpec("gaussian", False, "Masks only"),
    "image_binary": VariantSpec("binary", True, "Image + Masks"),
    "full": VariantSpec("gaussian", True, "Full model"),
}

BACKBONES = ("resnet18", "resnet18_lite0", "efficientnet_lite0")
"""resnet18: randomly initialised (the "no ImageNet" ablation); resnet18_lite0: that ResNet with an ImageNet
EfficientNet-Lite0 stream on the RGB beside it, fused at stride 8; efficientnet_lite0: Lite0 alone from
ImageNet, the masks through a stem of their own (`models/relnet.py`)."""

SPATIAL_BACKBONES = ("fast_scnn", "fast_scnn_lite0")
"""Spatial-RelNet's encoders: fast_scnn, the paper's, randomly initialised; fast_scnn_lite0: with an ImageNet
EfficientNet-Lite0 stream on the RGB beside it, fused at stride 8 (`models/spatial_relnet.py`)."""

OPTIMIZERS = ("sgd", "adamw")
