"""Spatial-RelNet training examples: (image, reference, cached teacher field), preloaded.

Every (image, reference, subject) of a teacher cache is one example: the network sees the image
and the reference's attention mask only (it never sees the subject: across examples it learns the
teacher's verdict averaged over the subjects the dataset offers), and is supervised with that
subject's field. Images are kept uint8 at the network's input size; fields as stored (float16).

Augmentation (`rng` given), kept exact for the targets:
- horizontal flip with probability 1/2: the image, the reference box and the field are mirrored
  and the field's `left` and `right` channels swap (relations are from the camera's viewpoint; the
  stride-8 grid mirrors onto itself because the teacher's input width is a multiple of 8);
- the photometric jitter of RelNet's training (`pairs.jitter`) on the RGB channels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from assistant.dataset.format import Dataset
from assistant.errors import DatasetError
from assistant.models.relnet_input import scale_box
from assistant.models.spatial_relnet import SpatialRelNetConfig, encode_input
from assistant.perception.boxes import Box
from assistant.training.pairs import FLIP_RELATION, flip_box, jitter
from assistant.training.teacher_cache import TeacherCache


@dataclass(frozen=True)
class SpatialExample:
    image_id: str
    reference: str
    subject: str
    reference_box: Box
    """At the network's input resolution."""


class SpatialExamples:
    """All cached (image, reference, subject) triples of a dataset, ready to batch."""

    def __init__(self, dataset: Dataset, cache: TeacherCache, config: SpatialRelNetConfig,
                 max_examples: int | None = None) -> None:
        self.config = config
        self.examples: list[SpatialExample] = []
        images: dict[str, int] = {}
        rgb, fields = [], []
        sx, sy = config.width / dataset.manifest.width, config.height / dataset.manifest.height
        for image_id, reference, subject in cache.entries():
            if max_examples is not None and len(self.examples) >= max_examples:
                break
            record = dataset.record_by_id(image_id)
            box = scale_box(record.object(reference).box, sx, sy, config.width, config.height)
            if image_id not in images:
                images[image_id] = len(rgb)
                rgb.append(cv2.resize(dataset.rgb(image_id), (config.width, config.height),
                                      interpolation=cv2.INTER_AREA))
            self.examples.append(SpatialExample(image_id, reference, subject, box))
            fields.append(cache.field(image_id, reference, subject).astype(np.float16))
        if not self.examples:
            raise DatasetError(f"the teacher cache {cache.folder} holds no examples; build it with: "
                               "assistant cache teacher --data DIR --relnet-weights RELNET --out DIR")
        self.image_index = np.array([images[e.image_id] for e in self.examples])
        self.images = np.stack(rgb)
        self.fields = np.stack(fields)

    def __len__(self) -> int:
        return len(self.examples)

    def encode(self, index: int, rng: np.random.Generator | None = None) -> tuple[torch.Tensor, np.ndarray]:
        """(4, H, W) input and (6, Hf, Wf) float32 field of one example; augmented with an rng."""
        example = self.examples[index]
        rgb = self.images[self.image_index[index]]
        box = example.reference_box
        field = self.fields[index].astype(np.float32)
        if rng is not None and rng.random() < 0.5:
            rgb = np.ascontiguousarray(rgb[:, ::-1])
            box = flip_box(box, self.config.width)
            field = np.ascontiguousarray(field[FLIP_RELATION, :, ::-1])
        x = encode_input(rgb, box, self.config)
        if rng is not None:
            x[:3] = torch.from_numpy(jitter(x[:3].numpy(), rng))
        return x, field

    def batch(self, indices, rng: np.random.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        items = [self.encode(int(i), rng) for i in indices]
        return torch.stack([x for x, _ in items]), torch.from_numpy(np.stack([f for _, f in items]))
