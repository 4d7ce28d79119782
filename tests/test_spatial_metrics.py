"""Table II metrics: each pinned on constructed maps with a known answer, plus the table rendering."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from assistant.dataset.ground_truth import distribution_from_points
from assistant.evaluation.spatial_metrics import (
    Aggregate,
    MapComparison,
    chi2_sf,
    compare,
    comparison_markdown,
    kruskal_wallis,
    normalise,
    random_to_mode_distance,
    sample_pixels,
    table_markdown,
)
from assistant.relation import Relation

H, W = 240, 320


def blob(u0: float, v0: float, sigma: float = 15.0) -> np.ndarray:
    """An isotropic Gaussian centred at (u0, v0), summing to 1."""
    v, u = np.mgrid[0:H, 0:W]
    g = np.exp(-((u - u0) ** 2 + (v - v0) ** 2) / (2 * sigma ** 2))
    return g / g.sum()


def box(u0: int, v0: int, size: int = 40) -> np.ndarray:
    """A uniform square distribution with its top-left corner at (u0, v0)."""
    m = np.zeros((H, W))
    m[v0:v0 + size, u0:u0 + size] = 1.0
    return m / m.sum()


# --- single comparisons ----------------------------------------------------------------------

def test_identical_maps_score_perfectly():
    """A map against itself: IoU 1 everywhere, zero divergences and distances, KW says same."""
    gt = blob(150, 110, sigma=20)
    c = compare(gt.copy(), gt, np.random.default_rng(0))
    assert (c.iou_25, c.iou_50, c.iou_75) == (1.0, 1.0, 1.0)
    assert c.kl == pytest.approx(0.0, abs=1e-9)
    assert c.js == pytest.approx(0.0, abs=1e-9)
    assert c.mode_px == 0.0
    assert c.centroid_px == pytest.approx(0.0, abs=1e-9)
    assert c.kw_same is True


@pytest.mark.slow
def test_kw_on_identical_maps_agrees_at_about_the_expected_rate():
    """Two independent 5 % tests (u and v of an isotropic blob): "same" in about 0.95^2 = 90 % of runs."""
    gt = blob(150, 110, sigma=20)
    share = np.mean([compare(gt, gt, np.random.default_rng(seed)).kw_same for seed in range(200)])
    assert 0.82 <= share <= 0.97


def test_sigmoid_scale_prediction_is_normalised_first():
    """pred may be any non-negative map: scaling it (or casting to float32) changes nothing."""
    gt = blob(150, 110)
    pred = blob(170, 100, sigma=25)
    a = compare(pred, gt, np.random.default_rng(3))
    b = compare((pred / pred.max()).astype(np.float32), gt, np.random.default_rng(3))
    assert a.mode_px == b.mode_px and a.kw_same == b.kw_same
    for name in ("iou_25", "iou_50", "iou_75", "centroid_px", "kl", "js"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-5), name


def test_disjoint_maps():
    """No overlap: IoU 0, JS at its maximum ln 2, KL = log(1 + 1/(area * eps)), KW says different."""
    gt, pred = box(20, 20), box(200, 150)
    c = compare(pred, gt, np.random.default_rng(0))
    assert (c.iou_25, c.iou_50, c.iou_75) == (0.0, 0.0, 0.0)
    assert c.js == pytest.approx(math.log(2), abs=1e-6)
    assert c.kl == pytest.approx(math.log(1 + 1 / (40 * 40 * 1e-12)), rel=1e-6)
    assert c.kl > 15
    assert c.kw_same is False


@pytest.mark.parametrize("dx, dy", [(30, -20), (0, 45), (12.4, 7.7), (-50.5, -3.2)])
def test_shifted_blob_distances_equal_the_shift(dx, dy):
    """A blob moved by (dx, dy): mode and centroid distance are hypot(dx, dy) (mode to the pixel)."""
    gt = blob(150, 110, sigma=12)
    pred = blob(150 + dx, 110 + dy, sigma=12)
    c = compare(pred, gt, np.random.default_rng(0))
    assert c.mode_px == pytest.approx(math.hypot(dx, dy), abs=1.0)
    assert c.centroid_px == pytest.approx(math.hypot(dx, dy), abs=0.01)
    assert c.kw_same is False


def test_half_overlapping_boxes_iou():
    """Two equal boxes shifted by half their width: intersection 1/2, union 3/2, IoU 1/3."""
    c = compare(box(100, 100), box(120, 100), np.random.default_rng(0))
    assert (c.iou_25, c.iou_50, c.iou_75) == pytest.approx((1 / 3, 1 / 3, 1 / 3))


def test_iou_thresholds_are_relative_to_each_maps_maximum():
    """Concentric blobs of different width: the IoU of each threshold is the ratio of the disc areas."""
    gt, pred = blob(160, 120, sigma=10), blob(160, 120, sigma=20)
    c = compare(pred, gt, np.random.default_rng(0))
    # g >= t max  <=>  r^2 <= 2 sigma^2 ln(1/t); areas scale with sigma^2, so IoU -> (10/20)^2 = 0.25.
    assert (c.iou_25, c.iou_50, c.iou_75) == pytest.approx((0.25, 0.25, 0.25), abs=0.02)


def test_uniform_prediction_against_a_peaked_ground_truth():
    """Random-pixel distance is the mean distance of all pixels to the gt mode (in expectation)."""
    gt = blob(60, 50, sigma=8)
    v, u = np.mgrid[0:H, 0:W]
    distances = np.hypot(u - 60, v - 50)
    expected, spread = distances.mean(), distances.std()

    assert random_to_mode_distance(gt, np.random.default_rng(1), samples=40_000) == pytest.approx(expected, rel=0.01)
    c = compare(np.ones((H, W)), gt, np.random.default_rng(2))
    assert abs(c.random_to_mode_px - expected) < 4 * spread / math.sqrt(100)
    # The uniform map's mode is its first pixel, (0, 0); every pixel is in its masks.
    assert c.mode_px == pytest.approx(math.hypot(60, 50))
    assert c.iou_50 == pytest.approx(np.count_nonzero(gt >= 0.5 * gt.max()) / gt.size)
    assert c.kw_same is False


def test_all_zero_prediction_is_uniform():
    """An all-zero map becomes uniform: same result as a constant map, KL(gt || U) = ln N - H(gt)."""
    gt = blob(150, 110)
    zero = compare(np.zeros((H, W)), gt, np.random.default_rng(5))
    assert zero == compare(np.full((H, W), 0.3), gt, np.random.default_rng(5))
    entropy = -float(np.sum(gt * np.log(gt + 1e-300)))
    assert zero.kl == pytest.approx(math.log(H * W) - entropy, rel=1e-6)
    assert np.all(np.isfinite([zero.kl, zero.js, zero.centroid_px]))


def test_bad_maps_are_refused():
    gt = blob(150, 110)
    with pytest.raises(ValueError, match="non-negative"):
        compare(-gt, gt, np.random.default_rng(0))
    with pytest.raises(ValueError, match="non-negative"):
        normalise(np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="same shape"):
        compare(np.ones((H, W + 1)), gt, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        normalise(np.ones((3, H, W)))


def test_compare_is_repeatable_with_a_seed():
    gt, pred = blob(150, 110), blob(175, 90, sigma=30)
    assert compare(pred, gt, np.random.default_rng(11)) == compare(pred, gt, np.random.default_rng(11))


def test_closer_prediction_scores_better_on_every_metric():
    """On real ground truth (sprayed points and the fixed kernel): nearer predictions score better."""
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.normal(200, 10, 60), rng.normal(100, 8, 60)]).clip([0, 0], [W - 1, H - 1])
    gt = distribution_from_points(points.astype(int), H, W)
    near = distribution_from_points((points + [8, 5]).astype(int), H, W, sigma=10.0)
    far = distribution_from_points((points + [-90, 60]).astype(int), H, W, sigma=10.0)
    a, b = compare(near, gt, np.random.default_rng(1)), compare(far, gt, np.random.default_rng(1))
    assert a.iou_25 > b.iou_25 and a.iou_50 > b.iou_50
    assert a.mode_px < b.mode_px and a.centroid_px < b.centroid_px
    assert a.kl < b.kl and a.js < b.js
    assert b.kw_same is False


# --- sampling and the Kruskal-Wallis test ----------------------------------------------------

def test_sample_pixels_follows_the_probabilities():
    """Draw frequencies match the map; zero-probability pixels (incl. the first) are never drawn."""
    p = np.array([[0.0, 0.5, 0.0], [0.2, 0.0, 0.3]])
    uv = sample_pixels(p, np.random.default_rng(0), samples=60_000)
    counts = np.zeros_like(p)
    np.add.at(counts, (uv[:, 1], uv[:, 0]), 1)
    assert counts[p == 0].sum() == 0
    np.testing.assert_allclose(counts / len(uv), p, atol=0.01)


def test_kruskal_wallis_textbook_two_groups():
    """Interleaved ranks: R = 25 and 30 of N = 10, so H = 12/110 * (625 + 900)/5 - 33 = 3/11."""
    h, p = kruskal_wallis([1, 3, 5, 7, 9], [2, 4, 6, 8, 10])
    assert h == pytest.approx(3 / 11)
    assert p == pytest.approx(0.6015081344405895)  # erfc(sqrt(3/22)); scipy.stats.kruskal agrees


def test_kruskal_wallis_three_groups_without_ties():
    """R = 3, 7, 11 (n = 2 each, N = 6): H = 12/42 * 179/2 - 21 = 32/7; 2 dof: p = exp(-H/2)."""
    h, p = kruskal_wallis([1, 2], [3, 4], [5, 6])
    assert h == pytest.approx(32 / 7)
    assert p == pytest.approx(math.exp(-16 / 7))


def test_kruskal_wallis_tie_correction():
    """Ties 1,1,1 | 2,2,2 | 2,2: uncorrected H = 5, correction 1 - 144/504, so H = 7, p = exp(-3.5)."""
    h, p = kruskal_wallis([1, 1, 1], [2, 2, 2], [2, 2])
    assert h == pytest.approx(7.0)
    assert p == pytest.approx(math.exp(-3.5))


def test_kruskal_wallis_two_groups_uses_one_dof():
    rng = np.random.default_rng(4)
    a, b = rng.normal(0, 1, 100), rng.normal(0.3, 1, 100)
    h, p = kruskal_wallis(a, b)
    assert h > 0
    assert p == pytest.approx(math.erfc(math.sqrt(h / 2)))
    assert kruskal_wallis(b, a) == pytest.approx((h, p))


def test_kruskal_wallis_extremes():
    """Identical groups cannot be told apart; well separated groups are told apart at once."""
    group = np.arange(100.0)
    assert kruskal_wallis(group, group.copy()) == pytest.approx((0.0, 1.0))
    assert kruskal_wallis([5, 5, 5], [5, 5]) == (0.0, 1.0)  # every value tied
    h, p = kruskal_wallis(group, group + 1000)
    assert p < 1e-6
    assert h == pytest.approx(12 / (200 * 201) * (5050 ** 2 + 15050 ** 2) / 100 - 3 * 201)  # ranks 1-100 | 101-200
    with pytest.raises(ValueError):
        kruskal_wallis([1, 2, 3])
    with pytest.raises(ValueError):
        kruskal_wallis([1, 2], [])


@pytest.mark.parametrize("x, dof, p", [
    (3.841458820694124, 1, 0.05), (6.634896601021214, 1, 0.01), (5.991464547107979, 2, 0.05),
    (7.814727903251178, 3, 0.05), (9.487729036781154, 4, 0.05), (11.070497693516351, 5, 0.05),
    (0.0, 3, 1.0),
])
def test_chi2_sf_matches_the_critical_value_table(x, dof, p):
    assert chi2_sf(x, dof) == pytest.approx(p, rel=1e-9)


# --- aggregation and tables ------------------------------------------------------------------

def _comparison(base: float, kw: bool) -> MapComparison:
    """Field k (in declaration order) holds base * (k + 1), so a swapped column shows up."""
    return MapComparison(iou_25=base, iou_50=2 * base, iou_75=3 * base, mode_px=4 * base, centroid_px=5 * base,
                         random_to_mode_px=6 * base, kl=7 * base, js=8 * base, kw_same=kw)


def _example() -> Aggregate:
    """left: bases 1 and 3 (KW yes, no); right: base 10 (KW yes)."""
    agg = Aggregate()
    agg.add(Relation.LEFT, _comparison(1, True))
    agg.add("left", _comparison(3, False))
    agg.add("right", _comparison(10, True))
    return agg


def _rows(markdown: str) -> dict[str, list[str]]:
    """Table rows by their first cell."""
    rows = {}
    for line in markdown.splitlines():
        if line.startswith("|") and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0]] = cells[1:]
    return rows


def test_aggregate_means_per_relation_and_over_relations():
    """Mean over relations is the mean of relation means (6), not the pooled mean (14/3)."""
    agg = _example()
    per = agg.relation_means()
    assert set(per) == {"left", "right"}
    assert per["left"]["iou_25"] == 2.0 and per["left"]["mode_px"] == 8.0 and per["left"]["kw_same"] == 0.5
    assert per["right"]["js"] == 80.0 and per["right"]["kw_same"] == 1.0
    mean = agg.mean()
    assert mean["iou_25"] == 6.0 and mean["mode_px"] == 24.0 and mean["js"] == 48.0
    assert mean["kw_same"] == 0.75
    assert agg.counts() == {"inside": 0, "left": 2, "right": 1, "in_front": 0, "behind": 0, "on_top": 0}


def test_aggregate_json():
    data = json.loads(json.dumps(_example().to_json()))
    assert data["cases"] == 3
    assert data["counts"]["left"] == 2
    assert data["mean"]["random_to_mode_px"] == 36.0
    assert data["per_relation"]["right"]["kl"] == 70.0


@pytest.mark.parametrize("relation", list(Relation))
def test_every_relation_has_its_column(relation):
    agg = Aggregate()
    agg.add(relation.value, _comparison(0.5, True))
    rows = _rows(table_markdown({"m": agg}))
    column = list(Relation).index(relation) + 1  # after Mean
    assert rows["IoU 0.25"][column] == "0.50"
    assert rows["Cases"][column] == "1"
    assert [c for i, c in enumerate(rows["IoU 0.25"][1:], 1) if i != column] == ["-"] * 5


def test_unknown_relation_is_refused():
    with pytest.raises(ValueError, match="known relations"):
        Aggregate().add("under", _comparison(1, True))


def test_table_ii_markdown():
    """Rows are the paper's metrics, columns Mean then the six relations, '-' where there are no cases."""
    text = table_markdown({"Spatial-RelNet": _example(), "Paste baseline": Aggregate()})
    assert "**Spatial-RelNet**" in text and "**Paste baseline**" in text
    first = text.split("**Paste baseline**")[0]
    rows = _rows(first)
    assert rows["Metric"] == ["Mean", "Inside", "Left", "Right", "In front", "Behind", "On top"]
    assert list(rows)[1:] == ["IoU 0.25", "IoU 0.5", "IoU 0.75", "Mode px", "Centroid px", "KL", "JS", "KW", "Cases"]
    assert rows["IoU 0.25"] == ["6.00", "-", "2.00", "10.00", "-", "-", "-"]
    assert rows["Mode px"] == ["24.0", "-", "8.0", "40.0", "-", "-", "-"]
    assert rows["JS"] == ["48.00", "-", "16.00", "80.00", "-", "-", "-"]
    assert rows["KW"] == ["0.75", "-", "0.50", "1.00", "-", "-", "-"]
    assert rows["Cases"] == ["3", "0", "2", "1", "0", "0", "0"]
    empty = _rows(text.split("**Paste baseline**")[1])
    assert empty["IoU 0.25"] == ["-"] * 7


def test_comparison_markdown():
    """One row per method with the mean over relations of every metric."""
    other = Aggregate()
    other.add("inside", _comparison(0.1, False))
    rows = _rows(comparison_markdown({"ours": _example(), "baseline": other}))
    assert rows["Method"] == ["IoU 0.25", "IoU 0.5", "IoU 0.75", "Mode px", "Centroid px", "Random px",
                              "KL", "JS", "KW", "Cases"]
    assert rows["ours"] == ["6.00", "12.00", "18.00", "24.0", "30.0", "36.0", "42.00", "48.00", "0.75", "3"]
    assert rows["baseline"] == ["0.10", "0.20", "0.30", "0.4", "0.5", "0.6", "0.70", "0.80", "0.00", "1"]
