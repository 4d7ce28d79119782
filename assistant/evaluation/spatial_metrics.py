"""The paper's Table II: how close a predicted placement map is to a ground-truth distribution.

`compare(pred, gt, rng)` gives one `MapComparison`; an `Aggregate` collects them per relation and
`table_markdown` / `comparison_markdown` render the paper's layout. The paper names the metrics
but not their details; the choices made here:

- Normalisation. Both maps are cast to float64 and divided by their sum, so `pred` may be a
  sigmoid map in [0, 1] or any non-negative map. An all-zero map (a network that predicts
  nothing, or a ground truth without sprayed points) becomes the uniform distribution, so every
  metric stays defined; callers should rather skip ground truths without points. Negative,
  non-finite or differently shaped inputs raise ValueError.
- IoU at t in `IOU_THRESHOLDS`. Each distribution is divided by its own maximum and thresholded
  at >= t; the IoU of the two binary masks is reported. (Dividing by the maximum makes the
  threshold mean "at least t of the peak", independent of how spread the map is.) Two empty
  masks would have IoU 1, but a normalised map always has a pixel at its maximum, so no mask is
  ever empty.
- Mode distance. Euclidean distance in pixels between the argmax pixels; ties go to the first
  pixel in row-major order (np.argmax).
- Centroid distance. Euclidean distance between the probability-weighted mean pixels (u, v).
- Random-pixel distance. Mean distance of `samples` pixels drawn uniformly from the image grid
  to the ground-truth mode: the reference the paper quotes (504.5 px) for the mode distance.
- KL(gt || pred) and JS(gt, pred), natural log (JS <= ln 2). `EPSILON` is added to every pixel
  of both distributions, which are then renormalised, so KL stays finite where pred is 0.
- Kruskal-Wallis. `samples` pixels are drawn from each distribution (with its probabilities,
  each draw independent). The test is 1-D, and the points are 2-D, so u and v are tested
  separately; a pair counts as "same distribution" iff both p-values are >= `KW_ALPHA`.
  H uses average ranks with the tie correction; the p-value comes from the chi-square
  distribution with k - 1 degrees of freedom (closed form, no scipy).
- Aggregation. Per relation, every metric is the mean over its comparisons; `kw_same` becomes
  the share of comparisons judged the same distribution (the paper's "KW" row). The "Mean"
  column is the unweighted mean of the per-relation means over relations that have at least
  one comparison (like the paper's "average over all relations"), not a pooled mean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Iterable, Sequence

import numpy as np

from assistant.relation import Relation

IOU_THRESHOLDS = (0.25, 0.5, 0.75)
"""Thresholds on map / max(map) of the IoU rows of Table II."""

EPSILON = 1e-12
"""Added to every pixel of both distributions (then renormalised) before KL and JS."""

KW_ALPHA = 0.05
"""Significance level of the Kruskal-Wallis test: p >= KW_ALPHA on u and on v means "same"."""

DEFAULT_SAMPLES = 100
"""Points drawn per distribution for the KW test and uniform pixels for the random distance."""


@dataclass(frozen=True)
class MapComparison:
    """All Table II metrics of one (prediction, ground truth) pair; distances in pixels."""

    iou_25: float
    iou_50: float
    iou_75: float
    mode_px: float
    centroid_px: float
    random_to_mode_px: float
    kl: float
    js: float
    kw_same: bool


METRIC_LABELS = {
    "iou_25": "IoU 0.25",
    "iou_50": "IoU 0.5",
    "iou_75": "IoU 0.75",
    "mode_px": "Mode px",
    "centroid_px": "Centroid px",
    "random_to_mode_px": "Random px",
    "kl": "KL",
    "js": "JS",
    "kw_same": "KW",
}
"""Every MapComparison field and its label in the tables."""

TABLE_II_ROWS = ("iou_25", "iou_50", "iou_75", "mode_px", "centroid_px", "kl", "js", "kw_same")
"""The rows of the paper's Table II (the random-pixel reference is quoted in its text, not the table)."""

RELATION_LABELS = {
    Relation.INSIDE: "Inside",
    Relation.LEFT: "Left",
    Relation.RIGHT: "Right",
    Relation.IN_FRONT: "In front",
    Relation.BEHIND: "Behind",
    Relation.ON_TOP: "On top",
}

_DECIMALS = {"mode_px": 1, "centroid_px": 1, "random_to_mode_px": 1}
"""Pixel distances get one decimal, everything else two (as in the paper)."""


# --- single maps -----------------------------------------------------------------------------

def normalise(values: np.ndarray) -> np.ndarray:
    """A float64 distribution summing to 1; all-zero maps become uniform so metrics stay defined."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2:
        raise ValueError(f"expected an (H, W) map, got shape {array.shape}")
    total = float(array.sum())
    if not math.isfinite(total) or array.min() < 0:
        raise ValueError("placement maps must be finite and non-negative")
    if total == 0:
        return np.full(array.shape, 1.0 / array.size)
    return array / total


def iou(a: np.ndarray, b: np.ndarray, threshold: float) -> float:
    """IoU of the masks map >= threshold * max(map), each map against its own maximum."""
    mask_a = a >= threshold * a.max()
    mask_b = b >= threshold * b.max()
    union = np.count_nonzero(mask_a | mask_b)
    return 1.0 if union == 0 else float(np.count_nonzero(mask_a & mask_b) / union)


def mode(p: np.ndarray) -> np.ndarray:
    """(u, v) of the most probable pixel (first one in row-major order on ties)."""
    v, u = np.unravel_index(int(np.argmax(p)), p.shape)
    return np.array([u, v], dtype=np.float64)


def centroid(p: np.ndarray) -> np.ndarray:
    """Probability-weighted mean pixel (u, v) of a distribution summing to 1."""
    return np.array([np.einsum("i,i->", p.sum(axis=0), np.arange(p.shape[1], dtype=np.float64)),
                     np.einsum("i,i->", p.sum(axis=1), np.arange(p.shape[0], dtype=np.float64))])


def random_to_mode_distance(gt: np.ndarray, rng: np.random.Generator, samples: int = DEFAULT_SAMPLES) -> float:
    """Mean distance of uniformly drawn pixels to the gt mode: what a guess scores on Mode."""
    height, width = gt.shape
    pixels = np.stack([rng.integers(0, width, samples), rng.integers(0, height, samples)], axis=1)
    return float(np.linalg.norm(pixels - mode(gt), axis=1).mean())


def divergences(gt: np.ndarray, pred: np.ndarray) -> tuple[float, float]:
    """(KL(gt || pred), JS(gt, pred)) in nats, after adding EPSILON and renormalising."""
    p = (gt + EPSILON) / (1.0 + EPSILON * gt.size)
    q = (pred + EPSILON) / (1.0 + EPSILON * pred.size)
    p_log_p, p_log_q = _dot(p, np.log(p)), _dot(p, np.log(q))
    q_log_q = _dot(q, np.log(q))
    sum_log_m = _dot(p + q, np.log(0.5 * (p + q)))
    kl = p_log_p - p_log_q
    js = 0.5 * (p_log_p + q_log_q - sum_log_m)
    return max(kl, 0.0), max(js, 0.0)


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """Sum of a * b without BLAS: a threaded BLAS dot costs milliseconds when the cores are busy."""
    return float(np.einsum("ij,ij->", a, b))


def sample_pixels(p: np.ndarray, rng: np.random.Generator, samples: int = DEFAULT_SAMPLES) -> np.ndarray:
    """(samples, 2) integer (u, v) pixels drawn independently with the distribution's probabilities."""
    cdf = np.cumsum(p, axis=None)
    index = np.searchsorted(cdf, rng.random(samples) * cdf[-1], side="right")
    v, u = np.divmod(np.minimum(index, cdf.size - 1), p.shape[1])
    return np.stack([u, v], axis=1)


# --- Kruskal-Wallis ----------------------------------------------------------------------------

def chi2_sf(x: float, dof: int) -> float:
    """P(X >= x) for a chi-square variable with integer dof (closed forms, so no scipy)."""
    if dof < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {dof}")
    if x <= 0:
        return 1.0
    if dof % 2 == 0:  # exp(-x/2) * sum_{i < dof/2} (x/2)^i / i!
        term = total = math.exp(-x / 2)
        for i in range(1, dof // 2):
            term *= (x / 2) / i
            total += term
    else:  # erfc(sqrt(x/2)) + sqrt(2/pi) exp(-x/2) * sum_{i=1}^{(dof-1)/2} x^(i-1/2) / (2i-1)!!
        total = math.erfc(math.sqrt(x / 2))
        term = math.sqrt(2 / math.pi) * math.exp(-x / 2) * math.sqrt(x)
        for i in range(1, (dof - 1) // 2 + 1):
            total += term
            term *= x / (2 * i + 1)
    return min(max(total, 0.0), 1.0)


def kruskal_wallis(*groups: Sequence[float]) -> tuple[float, float]:
    """(H, p): tie-corrected H and its chi-square p-value (k - 1 dof); all-equal values give (0, 1)."""
    if len(groups) < 2:
        raise ValueError("the Kruskal-Wallis test needs at least two groups")
    arrays = [np.asarray(g, dtype=np.float64).ravel() for g in groups]
    if any(a.size == 0 for a in arrays):
        raise ValueError("every Kruskal-Wallis group needs at least one value")
    values = np.concatenate(arrays)
    n = values.size
    _, inverse, counts = np.unique(values, return_inverse=True, return_counts=True)
    average_rank = np.cumsum(counts) - (counts - 1) / 2.0  # ranks start at 1; ties share the mean rank
    ranks = average_rank[inverse]
    tie_correction = 1.0 - float(np.sum(counts.astype(np.float64) ** 3 - counts)) / (n ** 3 - n)
    if tie_correction <= 0:
        return 0.0, 1.0
    bounds = np.cumsum([0] + [a.size for a in arrays])
    rank_term = sum(ranks[lo:hi].sum() ** 2 / (hi - lo) for lo, hi in zip(bounds[:-1], bounds[1:]))
    h = (12.0 / (n * (n + 1)) * rank_term - 3.0 * (n + 1)) / tie_correction
    h = max(float(h), 0.0)
    return h, chi2_sf(h, len(arrays) - 1)


def same_distribution(a: np.ndarray, b: np.ndarray, alpha: float = KW_ALPHA) -> bool:
    """KW on (N, 2) pixel samples: "same" iff neither the u test nor the v test rejects at alpha."""
    return all(kruskal_wallis(a[:, axis], b[:, axis])[1] >= alpha for axis in (0, 1))


# --- one comparison --------------------------------------------------------------------------

def compare(pred: np.ndarray, gt: np.ndarray, rng: np.random.Generator,
            samples: int = DEFAULT_SAMPLES) -> MapComparison:
    """Every Table II metric for one predicted map against one ground-truth distribution."""
    p, g = normalise(pred), normalise(gt)
    if p.shape != g.shape:
        raise ValueError(f"pred {p.shape} and gt {g.shape} must have the same shape")
    ious = [iou(p, g, t) for t in IOU_THRESHOLDS]
    kl, js = divergences(g, p)
    random_px = random_to_mode_distance(g, rng, samples)
    kw = same_distribution(sample_pixels(p, rng, samples), sample_pixels(g, rng, samples))
    return MapComparison(
        iou_25=ious[0], iou_50=ious[1], iou_75=ious[2],
        mode_px=float(np.linalg.norm(mode(p) - mode(g))),
        centroid_px=float(np.linalg.norm(centroid(p) - centroid(g))),
        random_to_mode_px=random_px, kl=kl, js=js, kw_same=kw,
    )


# --- aggregation and tables ------------------------------------------------------------------

@dataclass
class Aggregate:
    """Comparisons collected per relation id; means per relation and over relations."""

    by_relation: dict[str, list[MapComparison]] = field(default_factory=dict)

    def add(self, relation: Relation | str, comparison: MapComparison) -> None:
        self.by_relation.setdefault(Relation.parse(relation).value, []).append(comparison)

    def extend(self, relation: Relation | str, comparisons: Iterable[MapComparison]) -> None:
        for comparison in comparisons:
            self.add(relation, comparison)

    def counts(self) -> dict[str, int]:
        """Comparisons per relation id, every relation listed (0 where none)."""
        return {r.value: len(self.by_relation.get(r.value, [])) for r in Relation}

    def relation_means(self) -> dict[str, dict[str, float]]:
        """Per relation id (only those with comparisons): the mean of every metric; KW as a share."""
        means = {}
        for relation in Relation:
            rows = self.by_relation.get(relation.value)
            if rows:
                means[relation.value] = {f.name: float(np.mean([float(getattr(c, f.name)) for c in rows]))
                                         for f in fields(MapComparison)}
        return means

    def mean(self) -> dict[str, float]:
        """Unweighted mean of the per-relation means (NaN for every metric when nothing was added)."""
        per = list(self.relation_means().values())
        return {name: float(np.mean([m[name] for m in per])) if per else float("nan") for name in METRIC_LABELS}

    def to_json(self) -> dict:
        return {"mean": self.mean(), "per_relation": self.relation_means(), "counts": self.counts(),
                "cases": sum(self.counts().values())}


def _cell(metric: str, value: float | None) -> str:
    if value is None or math.isnan(value):
        return "-"
    return f"{value:.{_DECIMALS.get(metric, 2)}f}"


def _table_ii(aggregate: Aggregate) -> list[str]:
    """Rows = metrics, columns = Mean and the six relations, plus a Cases row."""
    per, mean, counts = aggregate.relation_means(), aggregate.mean(), aggregate.counts()
    lines = ["| Metric | Mean | " + " | ".join(RELATION_LABELS[r] for r in Relation) + " |",
             "|" + "---|" * (2 + len(Relation))]
    for metric in TABLE_II_ROWS:
        cells = [_cell(metric, per[r.value][metric]) if r.value in per else "-" for r in Relation]
        lines.append(f"| {METRIC_LABELS[metric]} | {_cell(metric, mean[metric])} | " + " | ".join(cells) + " |")
    lines.append(f"| Cases | {sum(counts.values())} | " + " | ".join(str(counts[r.value]) for r in Relation) + " |")
    return lines


def table_markdown(results: dict[str, Aggregate]) -> str:
    """The paper's Table II, one Markdown table per method (keyed by method name)."""
    blocks = [f"**{method}**\n\n" + "\n".join(_table_ii(aggregate)) for method, aggregate in results.items()]
    return "\n\n".join(blocks)


def comparison_markdown(results: dict[str, Aggregate]) -> str:
    """Methods side by side: one row per method, the mean over relations of every metric."""
    metrics = list(METRIC_LABELS)
    lines = ["| Method | " + " | ".join(METRIC_LABELS[m] for m in metrics) + " | Cases |",
             "|" + "---|" * (2 + len(metrics))]
    for method, aggregate in results.items():
        mean = aggregate.mean()
        lines.append(f"| {method} | " + " | ".join(_cell(m, mean[m]) for m in metrics)
                     + f" | {sum(aggregate.counts().values())} |")
    return "\n".join(lines)
