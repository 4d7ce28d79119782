"""The RelNet input variants of the paper's Table I (torch-free, so the CLI can list them cheaply)."""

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
