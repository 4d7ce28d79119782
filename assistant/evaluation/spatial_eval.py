"""The paper's evaluation of placement maps: every method against the test split's annotators.

Cases. For every test image, every reference that has ground truth (all visible objects) and
every relation whose pooled annotator distribution is not empty (nobody sprays "inside" a plate),
a method predicts six maps from the image and the reference box; the map of that relation is
compared with the distribution (`spatial_metrics.compare`) at the dataset's resolution (320 x 240;
network maps are upsampled bilinearly). Cases without sprayed points are counted, not scored.

Methods (`MapSource`): a Spatial-RelNet checkpoint (ours, the dense-distillation ablation and the
paste baseline are all such checkpoints), the uniform map (a floor), the oracle region itself
(`OracleRegionMaps`: the scores the annotators sprayed into), that region on the teacher's grid
(`OracleGridMaps`: a perfect teacher's field as training reads it), and the same annotators spraying once
more with other dice (`ResprayMaps`: the ground truth's own test-retest agreement, the ceiling a
map that knew the annotators' habits could hope for). `TeacherFieldMaps` scores a RelNet teacher's
own field before any Spatial-RelNet learns from it: what a teacher is worth, in minutes. Every
method sees the same random draws per case (the generator is seeded by (seed, image, reference,
relation)), so differences are the maps', not the dice's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np
from tqdm import tqdm

from assistant.dataset.format import Dataset, ImageRecord
from assistant.errors import DatasetError
from assistant.dataset.ground_truth import ImageGroundTruth, clarity_on_grid, respray
from assistant.evaluation.spatial_metrics import Aggregate, compare
from assistant.models.hallucination import ImplantOp
from assistant.models.relnet import RelNet, RelNetConfig
from assistant.models.spatial_relnet import SpatialRelNet, predict_maps
from assistant.relation import Relation
from assistant.scene.relations import clarity


class MapSource(Protocol):
    """A placement-map method under evaluation."""

    name: str

    def maps(self, rgb: np.ndarray, record: ImageRecord, reference: str, truth: ImageGroundTruth) -> np.ndarray:
        """float32 (6, H, W) maps at the dataset's resolution."""
        ...


@dataclass
class ModelMaps:
    name: str
    model: SpatialRelNet

    def maps(self, rgb, record, reference, truth):
        return predict_maps(self.model, rgb, record.object(reference).box)


@dataclass
class UniformMaps:
    name: str = "Uniform"

    def maps(self, rgb, record, reference, truth):
        return np.ones((len(Relation),) + rgb.shape[:2], np.float32)


@dataclass
class OracleRegionMaps:
    """The oracle's scores above 0.5 rescaled to (0, 1], as `placement.heatmaps.OracleHeatmaps`."""

    name: str = "Oracle region"

    def maps(self, rgb, record, reference, truth):
        scores = truth.scores[truth.references.index(reference)].astype(np.float32) / 255.0
        return clarity(scores)


@dataclass
class OracleGridMaps:
    """The oracle region as a teacher field hands it on: averaged over each cell of the stride-8 grid of a
    128 x 96 RelNet, then interpolated bilinearly between cell centres, as Spatial-RelNet training reads a
    field. The most a map learned from a perfect teacher on that grid could reach."""

    name: str = "Oracle on the teacher's grid"
    grid: tuple[int, int] = RelNetConfig().feature_size

    def maps(self, rgb, record, reference, truth):
        scores = truth.scores[truth.references.index(reference)].astype(np.float32) / 255.0
        height, width = scores.shape[1:]
        return np.stack([cv2.resize(cell, (width, height), interpolation=cv2.INTER_LINEAR)
                         for cell in clarity_on_grid(scores, self.grid)])


@dataclass
class TeacherFieldMaps:
    """A RelNet teacher's field for the reference, interpolated between cell centres as training reads it.

    The field needs a subject to implant (or paste); the annotators sprayed for a small hypothetical
    one, so the subject is the other visible object with the smallest box. An image with no other
    object gets uniform maps. A diagnostic: it says how good the signal is that Spatial-RelNet would
    learn from, without training it.
    """

    name: str
    model: RelNet
    dataset: Dataset
    teacher: str = "implant"
    implant_op: ImplantOp = ImplantOp.ADD

    def maps(self, rgb, record, reference, truth):
        from assistant.training.teacher_cache import pair_teacher

        height, width = rgb.shape[:2]
        others = [o for o in record.objects if o.name != reference]
        if not others:
            return np.ones((len(Relation), height, width), np.float32)
        subject = min(others, key=lambda o: (o.box.width * o.box.height, o.name)).name
        field = pair_teacher(self.model, self.dataset, record, reference, subject, self.teacher,
                             implant_op=self.implant_op).field().numpy()
        return np.stack([cv2.resize(cell, (width, height), interpolation=cv2.INTER_LINEAR) for cell in field])


@dataclass
class ResprayMaps:
    """The annotators asked again (seeded per image and reference, independent of the ground truth's dice)."""

    name: str = "Annotators again"
    seed: int = 1

    def maps(self, rgb, record, reference, truth):
        box = record.object(reference).box
        rng = np.random.default_rng([self.seed, record.scene, record.view, truth.references.index(reference)])
        return respray(truth, reference, box.center, float(np.hypot(box.width, box.height) / 2), rng)


@dataclass
class SpatialEvaluation:
    results: dict[str, Aggregate]
    cases: int
    skipped_empty: int
    images: int


def evaluate_spatial(dataset: Dataset, sources: list[MapSource], limit: int | None = None, seed: int = 0,
                     progress: bool = True) -> SpatialEvaluation:
    """Score every source on the first `limit` ground-truth images (all when None)."""
    ids = [r.image_id for r in dataset.records() if r.has_ground_truth]
    if not ids:
        raise DatasetError(f"{dataset.folder} has no ground truth; evaluate on a test split generated with it "
                           "(assistant dataset generate --split test ...)")
    ids = ids[:limit] if limit else ids
    results = {source.name: Aggregate() for source in sources}
    cases = skipped = 0
    for image_index, image_id in enumerate(tqdm(ids, desc="eval spatial", unit="img", disable=not progress,
                                                dynamic_ncols=True)):
        record = dataset.record_by_id(image_id)
        truth = dataset.ground_truth(image_id)
        rgb = dataset.rgb(image_id)
        for slot, reference in enumerate(truth.references):
            targets = {r: truth.distribution(reference, r) for r in Relation}
            present = [r for r, d in targets.items() if d.sum() > 0]
            skipped += len(Relation) - len(present)
            if not present:
                continue
            cases += len(present)
            for source in sources:
                maps = source.maps(rgb, record, reference, truth)
                for relation in present:
                    rng = np.random.default_rng([seed, image_index, slot, relation.channel])
                    results[source.name].add(relation, compare(maps[relation.channel], targets[relation], rng))
    return SpatialEvaluation(results, cases, skipped, len(ids))
