"""Relation-pair examples for RelNet: every (image, subject, reference) with exactly one relation.

An ordered pair of visible objects whose oracle verdict holds exactly one relation becomes one
example (pairs with two relations, e.g. "on top" and "left" at once, are left out: a softmax
classifier has one right answer per example). Pairs with no relation are left out too, unless
the RelNet learns them (`RelNetConfig.learns_unrelated`: the "no relation" class, or a graded
RelNet): then they are examples of label `NONE_CLASS`. Every example also carries the oracle's
clarity of each relation (`clarity`), the targets of a graded RelNet. Directional relations vastly outnumber
`inside` / `on_top`, so training draws batches with `BalancedSampler`: each example's class is
drawn uniformly, then an example of that class uniformly (with replacement).

Images are decoded once and kept resized to the network's input size (uint8; 4500 images at
128 x 96 take ~170 MB), masks are computed per example (cheap at that size).

Augmentation (`augment=True`, training only), chosen to keep the labels exact:
- horizontal flip with probability 1/2, swapping the labels `left` <-> `right` (relations are
  from the camera's point of view, so a mirrored image mirrors them; the others are unchanged);
- photometric jitter on the normalised RGB channels: contrast around each channel's mean and an
  overall scale x U(0.8, 1.2), per-channel gain x U(0.95, 1.05);
- optionally (`channel_shuffle` > 0, off by default) a random permutation of the R, G, B channels
  with that probability: colour then says nothing about an object's kind (the seen trays and the
  unseen boards are both wood-coloured), so the network has to go by shape;
- optionally (`object_recolour` > 0, off by default; needs `segmentation=True`) every segment of
  the image (each object, the table, the background) gets its own random channel permutation and
  per-channel gains x U(0.6, 1.4) with that probability: colour then says nothing about any one
  object (a global shuffle keeps the colours of all objects in step, so a tray and the table
  beside it keep their contrast).
No crops or rotations: they would move boxes across the image border and change what "in front"
looks like from an oblique camera.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from assistant.dataset.format import Dataset
from assistant.errors import DatasetError
from assistant.models.relnet import NONE_CLASS, RelNetConfig
from assistant.models.relnet_input import attention_mask, input_boxes, resize_rgb, rgb_channels
from assistant.perception.boxes import Box
from assistant.relation import Relation
from assistant.scene.relations import clarity

RELATIONS = list(Relation)
FLIP_RELATION = np.array([RELATIONS.index({Relation.LEFT: Relation.RIGHT, Relation.RIGHT: Relation.LEFT}.get(r, r))
                          for r in RELATIONS])
"""Relation channel -> its mirror image's channel (left <-> right)."""
FLIP_LABEL = np.append(FLIP_RELATION, NONE_CLASS)
"""The same for class labels, "no relation" included."""
CLASS_NAMES = [r.value for r in RELATIONS] + ["none"]
"""Label names by index; "none" only occurs with a none-class RelNet."""


@dataclass(frozen=True)
class PairExample:
    """One labelled pair; boxes at the network's input resolution."""

    image: int  # index into PairDataset.image_ids
    subject: str
    reference: str
    subject_box: Box
    reference_box: Box
    label: int  # Relation channel, or NONE_CLASS
    clarity: np.ndarray  # float32 (6,): clip(2 * (score - 0.5), 0, 1) per relation, in Relation order


class PairDataset:
    """All single-relation pairs of a dataset split, with images preloaded at input size."""

    def __init__(self, dataset: Dataset, config: RelNetConfig, max_images: int | None = None,
                 segmentation: bool = False) -> None:
        self.config = config
        self.folder = dataset.folder
        ids = dataset.image_ids[:max_images] if max_images else dataset.image_ids
        if not ids:
            raise DatasetError(f"{dataset.folder} holds no images yet; generate the dataset first")
        width, height = dataset.manifest.width, dataset.manifest.height
        self.image_ids: list[str] = []
        self.images: list[np.ndarray] = []
        self.segmentations: list[np.ndarray] | None = [] if segmentation else None
        self.examples: list[PairExample] = []
        self.skipped_multi = 0
        self.skipped_none = 0
        for image_id in ids:
            record = dataset.record_by_id(image_id)
            boxes = {o.name: o.box for o in record.objects}
            kept = []
            for pair in record.pairs:
                if len(pair.relations) > 1 or (not pair.relations and not config.learns_unrelated):
                    self.skipped_multi += len(pair.relations) > 1
                    self.skipped_none += len(pair.relations) == 0
                    continue
                if pair.subject not in boxes or pair.reference not in boxes:
                    continue
                subject_box, reference_box = input_boxes([boxes[pair.subject], boxes[pair.reference]], width, height, config)
                kept.append((pair, subject_box, reference_box))
            if not kept:
                continue
            index = len(self.image_ids)
            self.image_ids.append(image_id)
            self.images.append(resize_rgb(dataset.rgb(image_id), config))
            if self.segmentations is not None:
                self.segmentations.append(cv2.resize(dataset.segmentation(image_id), (config.width, config.height),
                                                     interpolation=cv2.INTER_NEAREST))
            for pair, subject_box, reference_box in kept:
                label = pair.relations[0].channel if pair.relations else NONE_CLASS
                self.examples.append(PairExample(index, pair.subject, pair.reference, subject_box, reference_box,
                                                 label, relation_clarity(pair.scores)))
        self.labels = np.array([e.label for e in self.examples], np.int64)

    def __len__(self) -> int:
        return len(self.examples)

    def class_counts(self) -> dict[str, int]:
        counts = Counter(self.labels.tolist())
        return {name: int(counts.get(i, 0)) for i, name in enumerate(CLASS_NAMES[:self.num_label_classes])}

    @property
    def num_label_classes(self) -> int:
        """Distinct labels: the six relations, and "none" when pairs in no relation are kept."""
        return len(RELATIONS) + int(self.config.learns_unrelated)

    def encode(self, index: int, rng: np.random.Generator | None = None,
               channel_shuffle: float = 0.0, object_recolour: float = 0.0) -> tuple[torch.Tensor, int]:
        """(5, H, W) input and label of one example; augmented when an rng is given."""
        x, label, _ = self.encode_with_clarity(index, rng, channel_shuffle, object_recolour)
        return x, label

    def encode_with_clarity(self, index: int, rng: np.random.Generator | None = None,
                            channel_shuffle: float = 0.0,
                            object_recolour: float = 0.0) -> tuple[torch.Tensor, int, np.ndarray]:
        """`encode` plus the (6,) clarity targets, mirrored with the image."""
        example = self.examples[index]
        rgb = self.images[example.image]
        subject, reference, label = example.subject_box, example.reference_box, example.label
        graded = example.clarity
        if rng is not None and object_recolour > 0 and rng.random() < object_recolour:
            if self.segmentations is None:
                raise ValueError("object recolouring needs the segmentation: PairDataset(..., segmentation=True)")
            rgb = recolour_segments(rgb, self.segmentations[example.image], rng)
        if rng is not None and channel_shuffle > 0 and rng.random() < channel_shuffle:
            rgb = rgb[..., rng.permutation(3)]
        if rng is not None and rng.random() < 0.5:
            rgb = rgb[:, ::-1]
            subject, reference = flip_box(subject, self.config.width), flip_box(reference, self.config.width)
            label = int(FLIP_LABEL[label])
            graded = graded[FLIP_RELATION]
        image = rgb_channels(np.ascontiguousarray(rgb), self.config)
        if rng is not None and self.config.spec.uses_image:
            image = jitter(image, rng)
        channels = np.concatenate([image, attention_mask(reference, self.config)[None],
                                   attention_mask(subject, self.config)[None]], axis=0)
        return torch.from_numpy(channels), label, graded

    def batch(self, indices, rng: np.random.Generator | None = None,
              channel_shuffle: float = 0.0, object_recolour: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 5, H, W) inputs and (B,) int64 labels."""
        x, labels, _ = self.batch_with_clarity(indices, rng, channel_shuffle, object_recolour)
        return x, labels

    def batch_with_clarity(self, indices, rng: np.random.Generator | None = None, channel_shuffle: float = 0.0,
                           object_recolour: float = 0.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """`batch` plus the (B, 6) float32 clarity targets."""
        items = [self.encode_with_clarity(int(i), rng, channel_shuffle, object_recolour) for i in indices]
        return (torch.stack([x for x, _, _ in items]), torch.tensor([y for _, y, _ in items], dtype=torch.int64),
                torch.from_numpy(np.stack([c for _, _, c in items]).astype(np.float32)))


def relation_clarity(scores: dict[Relation, float]) -> np.ndarray:
    """float32 (6,): how clearly each relation holds (`scene.relations.clarity`), in Relation order."""
    return clarity(np.array([scores[r] for r in RELATIONS], np.float32))


def recolour_segments(rgb: np.ndarray, segmentation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """uint8 (H, W, 3): each segment id's pixels with their own channel permutation and gains."""
    permutations = np.argsort(rng.random((256, 3)), axis=1)
    gains = rng.uniform(0.6, 1.4, size=(256, 3)).astype(np.float32)
    permuted = np.take_along_axis(rgb, permutations[segmentation], axis=2).astype(np.float32)
    return np.clip(permuted * gains[segmentation], 0, 255).astype(np.uint8)


def flip_box(box: Box, width: int) -> Box:
    """The box mirrored left-right in an image `width` pixels wide."""
    return Box(width - box.u1, box.v0, width - box.u0, box.v1)


def jitter(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Brightness / contrast / colour gain on the normalised image (applied around the mean)."""
    brightness, contrast = rng.uniform(0.8, 1.2, size=2)
    gain = rng.uniform(0.95, 1.05, size=(3, 1, 1))
    mean = image.mean(axis=(1, 2), keepdims=True)
    return (((image - mean) * contrast + mean) * brightness * gain).astype(np.float32)


class BalancedSampler:
    """Class-balanced batches that depend only on (seed, step): resuming reproduces them exactly.

    Classes with no example are never drawn.
    """

    def __init__(self, labels: np.ndarray, seed: int, num_classes: int = len(RELATIONS)) -> None:
        self.seed = seed
        self.by_class = [np.flatnonzero(labels == c) for c in range(num_classes)]
        self.present = [c for c, idx in enumerate(self.by_class) if idx.size]
        if not self.present:
            raise DatasetError("no single-relation pairs to train on")

    def rng(self, step: int) -> np.random.Generator:
        """The generator for a step's batch and augmentation."""
        return np.random.default_rng([self.seed, step])

    def indices(self, step: int, batch: int) -> tuple[np.ndarray, np.random.Generator]:
        rng = self.rng(step)
        classes = rng.choice(self.present, size=batch)
        picks = np.array([self.by_class[c][rng.integers(self.by_class[c].size)] for c in classes], np.int64)
        return picks, rng
