"""RelNet evaluation: per-relation accuracy and their mean (the paper's Table I layout).

"Accuracy" of a relation is the fraction of that relation's single-relation pairs classified as
it (per-class recall); "mean" is the unweighted mean over the relations that have examples, as
the paper's "average accuracy over all relations". The pooled accuracy over all pairs is
reported beside it (dominated by the directional relations). A none-class RelNet is scored on
the same six relations (a relation pair it calls "no relation" is an error) and, apart, on the
pairs in no relation (`none`: the share it calls "no relation"); the mean stays over the six.
A graded RelNet (six sigmoid clarities, no "none" output) is scored by its argmax on the relation
pairs only, like a six-way one; the pairs in no relation it trained on are left out.

`by_reference` splits the same predictions by the reference object's type: on the test split that
shows which unseen objects a relation fails on (e.g. "on top" of a board taken for "inside").
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from tqdm import tqdm

from assistant.models.device import model_device
from assistant.models.relnet import NONE_CLASS, RelNet
from assistant.relation import Relation
from assistant.training.pairs import CLASS_NAMES, PairDataset


@dataclass(frozen=True)
class RelNetScores:
    per_relation: dict[str, float | None]  # None where the split has no example of the relation
    counts: dict[str, int]
    mean: float
    pooled: float
    confusion: list[list[int]]  # rows = true class, columns = predicted, in Relation order (+ none)
    none: float | None = None  # recall of "no relation" (none-class RelNets on a split with such pairs)
    by_reference: dict[str, dict[str, dict]] | None = None  # see `by_reference`; only when asked for

    def to_json(self) -> dict:
        data = {"mean": self.mean, "per_relation": self.per_relation, "pooled": self.pooled,
                "counts": self.counts, "confusion": self.confusion, "none": self.none}
        return data | ({"by_reference": self.by_reference} if self.by_reference is not None else {})


def predict(model: RelNet, pairs: PairDataset, batch: int = 64, limit: int | None = None,
            progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(predicted, true) labels over the first `limit` examples (all by default), no augmentation."""
    n = len(pairs) if limit is None else min(limit, len(pairs))
    was_training = model.training
    device = model_device(model)
    model.eval()
    predicted = []
    with torch.inference_mode():
        for start in tqdm(range(0, n, batch), desc="eval", unit="batch", disable=not progress, leave=False):
            x, _ = pairs.batch(range(start, min(start + batch, n)))
            predicted.append(model(x.to(device)).argmax(1).cpu().numpy())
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


def by_reference(references: list[str], predicted: np.ndarray, true: np.ndarray) -> dict[str, dict[str, dict]]:
    """{reference type: {true relation: {"pairs", "accuracy", "mistaken_for": {label: count}}}}."""
    groups: dict[str, dict[str, dict]] = {}
    for reference, p, t in zip(references, predicted.tolist(), true.tolist()):
        group = groups.setdefault(reference, {}).setdefault(CLASS_NAMES[t], {"pairs": 0, "correct": 0, "mistaken_for": {}})
        group["pairs"] += 1
        if p == t:
            group["correct"] += 1
        else:
            group["mistaken_for"][CLASS_NAMES[p]] = group["mistaken_for"].get(CLASS_NAMES[p], 0) + 1
    for relations in groups.values():
        for group in relations.values():
            group["accuracy"] = group.pop("correct") / group["pairs"]
    return {name: dict(sorted(groups[name].items())) for name in sorted(groups)}


def evaluate(model: RelNet, pairs: PairDataset, batch: int = 64, limit: int | None = None,
             progress: bool = False, per_reference: bool = False) -> RelNetScores:
    predicted, true = predict(model, pairs, batch=batch, limit=limit, progress=progress)
    references = [e.reference for e in pairs.examples[:len(true)]]
    if model.config.graded:
        related = true < len(Relation)
        predicted, true = predicted[related], true[related]
        references = [r for r, keep in zip(references, related) if keep]
    result = scores(predicted, true, model.config.num_classes)
    if per_reference:
        result = replace(result, by_reference=by_reference(references, predicted, true))
    return result


def weakest_groups(by_ref: dict[str, dict[str, dict]], below: float = 0.9) -> list[str]:
    """One line per (reference, relation) scored below `below`, worst first."""
    rows = [(g["accuracy"], name, relation, g) for name, relations in by_ref.items() for relation, g in relations.items()
            if g["accuracy"] < below]
    lines = []
    for accuracy, name, relation, g in sorted(rows, key=lambda row: row[0]):
        wrong = ", ".join(f"{label} {n}" for label, n in sorted(g["mistaken_for"].items(), key=lambda kv: -kv[1]))
        lines.append(f"  {relation} the {name}: {100 * accuracy:.1f} % of {g['pairs']} (taken for {wrong})")
    return lines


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
