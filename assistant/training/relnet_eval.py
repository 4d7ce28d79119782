"""RelNet evaluation: per-relation accuracy and their mean (the paper's Table I layout).

"Accuracy" of a relation is the fraction of that relation's single-relation pairs classified as
it (per-class recall); "mean" is the unweighted mean over the relations that have examples, as
the paper's "average accuracy over all relations". The pooled accuracy over all pairs is
reported beside it (dominated by the directional relations). A none-class RelNet is scored on
the same six relations (a relation pair it calls "no relation" is an error) and, apart, on the
pairs in no relation (`none`: the share it calls "no relation"); the mean stays over the six.
A graded RelNet (six sigmoid clarities, no "none" output) is scored by its argmax on the relation
pairs only, like a six-way one; the pairs in no relation it trained on are left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from assistant.models.relnet import NONE_CLASS, RelNet
from assistant.relation import Relation
from assistant.training.pairs import PairDataset


@dataclass(frozen=True)
class RelNetScores:
    per_relation: dict[str, float | None]  # None where the split has no example of the relation
    counts: dict[str, int]
    mean: float
    pooled: float
    confusion: list[list[int]]  # rows = true class, columns = predicted, in Relation order (+ none)
    none: float | None = None  # recall of "no relation" (none-class RelNets on a split with such pairs)

    def to_json(self) -> dict:
        return {"mean": self.mean, "per_relation": self.per_relation, "pooled": self.pooled,
                "counts": self.counts, "confusion": self.confusion, "none": self.none}


def predict(model: RelNet, pairs: PairDataset, batch: int = 64, limit: int | None = None,
            progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(predicted, true) labels over the first `limit` examples (all by default), no augmentation."""
    n = len(pairs) if limit is None else min(limit, len(pairs))
    was_training = model.training
    model.eval()
    predicted = []
    with torch.inference_mode():
        for start in tqdm(range(0, n, batch), desc="eval", unit="batch", disable=not progress, leave=False):
            x, _ = pairs.batch(range(start, min(start + batch, n)))
            predicted.append(model(x).argmax(1).numpy())
    model.train(was_training)
    return (np.concatenate(predicted) if predicted else np.zeros(0, np.int64)), pairs.labels[:n]


def scores(predicted: np.ndarray, true: np.ndarray, num_classes: int = len(Relation)) -> RelNetScores:
    k = num_classes
    confusion = np.zeros((k, k), np.int64)
    np.add.at(confusion, (true, predicted), 1)
    per, counts = {}, {}
    for i, relation in enumerate(Relation):
        total = int(confusion[i].sum())
        counts[relation.value] = total
        per[relation.value] = float(confusion[i, i] / total) if total else None
    present = [v for v in per.values() if v is not None]
    none = None
    if k > len(Relation):
        counts["none"] = total = int(confusion[NONE_CLASS].sum())
        none = float(confusion[NONE_CLASS, NONE_CLASS] / total) if total else None
    return RelNetScores(per_relation=per, counts=counts, mean=float(np.mean(present)) if present else 0.0,
                        pooled=float((predicted == true).mean()) if true.size else 0.0, confusion=confusion.tolist(),
                        none=none)


def evaluate(model: RelNet, pairs: PairDataset, batch: int = 64, limit: int | None = None,
             progress: bool = False) -> RelNetScores:
    predicted, true = predict(model, pairs, batch=batch, limit=limit, progress=progress)
    if model.config.graded:
        related = true < len(Relation)
        predicted, true = predicted[related], true[related]
    return scores(predicted, true, model.config.num_classes)


def table_markdown(rows: list[tuple[str, RelNetScores]]) -> str:
    """The paper's Table I: Model | Mean | Inside | Left | Right | In Front | Behind | On Top (in %)."""
    names = {"inside": "Inside", "left": "Left", "right": "Right", "in_front": "In Front", "behind": "Behind",
             "on_top": "On Top"}
    header = "| Model | Mean | " + " | ".join(names[r.value] for r in Relation) + " |"
    lines = [header, "|" + "---|" * (2 + len(Relation))]
    for label, s in rows:
        cells = ["-" if s.per_relation[r.value] is None else f"{100 * s.per_relation[r.value]:.1f}" for r in Relation]
        lines.append(f"| {label} | {100 * s.mean:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
