"""Implanting subject features: the summation (and the replacing ablation), its locality, batching, and the
posterior field."""

from __future__ import annotations

import pytest
import torch

from assistant.models.hallucination import (Hallucinator, ImplantOp, MaskMode, cut_slice, feature_cells, grid_cells,
                                            implant, implant_one, moved_box)
from assistant.models.relnet import RelNet, RelNetConfig
from assistant.models.relnet_input import attention_mask
from assistant.perception.boxes import Box

CFG = RelNetConfig(width=64, height=48, base_width=8)


@pytest.fixture(scope="module")
def model() -> RelNet:
    torch.manual_seed(0)
    return RelNet(CFG).eval()


def test_zero_slice_changes_nothing(model):
    """phi(M_o, 0, u, v) == M_o, and the posterior is the unmodified one."""
    torch.manual_seed(1)
    m = model.features(torch.randn(1, 5, 48, 64))[0]
    cells = grid_cells(CFG.feature_size)
    out = implant(m, torch.zeros(16, 2, 3), torch.tensor([2, 3]), cells)
    assert torch.equal(out, m.expand_as(out))
    with torch.no_grad():
        assert torch.allclose(model.head(out[:1]), model.head(m[None]))


@pytest.mark.parametrize("u,v", [(3, 2), (0, 0), (7, 5), (7, 0)])
def test_implant_touches_only_the_expected_cells(u, v):
    """A 3x2 (h x w) slice centred at (u, v) changes exactly rows v-1..v+1, cols u-1..u (clipped), by s."""
    m = torch.randn(4, 6, 8)
    s = torch.rand(4, 3, 2) + 1.0
    out = implant(m, s, torch.tensor([3, 2]), torch.tensor([[u, v]]))[0]
    changed = (out != m).any(0)
    expected = torch.zeros(6, 8, dtype=torch.bool)
    expected[max(v - 1, 0):v + 2, max(u - 1, 0):u + 1] = True
    assert torch.equal(changed, expected)
    assert torch.allclose(out, implant_one(m, s, u, v))


def test_batched_implant_equals_looped():
    """One vectorised call over many cells and differently sized slices == one implant at a time."""
    torch.manual_seed(2)
    maps = torch.randn(5, 4, 6, 8)
    sizes = torch.tensor([[1, 1], [3, 2], [2, 4], [6, 8], [3, 3]])
    slices = torch.zeros(5, 4, 6, 8)
    for i, (h, w) in enumerate(sizes.tolist()):
        slices[i, :, :h, :w] = torch.randn(4, h, w)
    cells = torch.tensor([[0, 0], [7, 5], [4, 3], [2, 1], [6, 0]])
    out = implant(maps, slices, sizes, cells)
    for i, (h, w) in enumerate(sizes.tolist()):
        u, v = cells[i].tolist()
        assert torch.allclose(out[i], implant_one(maps[i], slices[i, :, :h, :w], u, v))


@pytest.mark.parametrize("u,v", [(3, 2), (0, 0), (7, 5)])
def test_replace_overwrites_the_covered_cells_with_the_slice(u, v):
    """REPLACE: inside the slice's (clipped) footprint the map equals the slice, outside it is untouched."""
    m = torch.randn(4, 6, 8)
    s = torch.rand(4, 3, 2) + 1.0
    out = implant(m, s, torch.tensor([3, 2]), torch.tensor([[u, v]]), ImplantOp.REPLACE)[0]
    footprint = torch.zeros(6, 8, dtype=torch.bool)
    footprint[max(v - 1, 0):v + 2, max(u - 1, 0):u + 1] = True
    assert torch.equal(out[:, ~footprint], m[:, ~footprint])
    top, left = v - 1, u - 1
    for j, k in footprint.nonzero().tolist():
        assert torch.equal(out[:, j, k], s[:, j - top, k - left])
    assert torch.allclose(out, implant_one(m, s, u, v, ImplantOp.REPLACE))
    # the sum would have kept the scene's features under the slice
    assert not torch.allclose(out, implant(m, s, torch.tensor([3, 2]), torch.tensor([[u, v]]))[0])


def test_max_keeps_the_stronger_feature_on_the_footprint():
    """MAX: on the footprint each value is max(scene, slice); off it nothing moves; a zero slice is a no-op."""
    m = torch.rand(4, 6, 8)
    s = torch.rand(4, 3, 2)
    out = implant(m, s, torch.tensor([3, 2]), torch.tensor([[3, 2]]), ImplantOp.MAX)[0]
    footprint = torch.zeros(6, 8, dtype=torch.bool)
    footprint[1:4, 2:4] = True
    assert torch.equal(out[:, ~footprint], m[:, ~footprint])
    assert torch.equal(out[:, footprint], torch.maximum(m[:, 1:4, 2:4], s).reshape(4, -1))
    assert torch.equal(out, implant_one(m, s, 3, 2, ImplantOp.MAX))
    assert torch.equal(implant(m, torch.zeros(4, 3, 2), torch.tensor([3, 2]), torch.tensor([[3, 2]]), ImplantOp.MAX)[0], m)


def test_batched_replace_with_padded_slices_equals_looped():
    """Zero padding beyond a slice's true size must not erase scene cells when replacing (or taking the max)."""
    torch.manual_seed(4)
    maps = torch.randn(4, 4, 6, 8)
    sizes = torch.tensor([[1, 1], [3, 2], [2, 4], [3, 3]])
    slices = torch.zeros(4, 4, 3, 4)
    for i, (h, w) in enumerate(sizes.tolist()):
        slices[i, :, :h, :w] = torch.randn(4, h, w)
    cells = torch.tensor([[0, 0], [7, 5], [4, 3], [2, 1]])
    for op in (ImplantOp.REPLACE, ImplantOp.MAX):
        out = implant(maps, slices, sizes, cells, op)
        for i, (h, w) in enumerate(sizes.tolist()):
            u, v = cells[i].tolist()
            assert torch.equal(out[i], implant_one(maps[i], slices[i, :, :h, :w], u, v, op))
            assert int((out[i] != maps[i]).any(0).sum()) <= h * w


def test_implant_changes_only_expected_cells_before_layer3(model):
    """In a real network's M_o, implanting a real slice at (u, v) changes only the cells it covers."""
    torch.manual_seed(3)
    m = model.features(torch.randn(1, 5, 48, 64))[0]
    box = Box(10, 12, 30, 20)
    s = cut_slice(m, box)
    r0, r1, c0, c1 = feature_cells(box, CFG.feature_size)
    assert s.shape == (16, r1 - r0, c1 - c0) == (16, 2, 3)
    out = implant(m, s, torch.tensor(s.shape[-2:]), torch.tensor([[5, 3]]))[0]
    changed = (out != m).any(0)
    expected = torch.zeros(CFG.feature_size, dtype=torch.bool)
    expected[2:4, 4:7] = True
    assert torch.equal(changed, expected & (s.abs().sum(0).max() > 0))


def test_slice_resampling():
    """slice_size resamples the cut slice to a fixed size (the paper's 10x10)."""
    m = torch.randn(16, 6, 8)
    assert cut_slice(m, Box(0, 0, 16, 8), slice_size=(10, 10)).shape == (16, 10, 10)


def test_moved_box_is_centred_on_the_cell():
    b = moved_box(Box(0, 0, 9, 5), (2, 1), 64, 48)
    assert (b.width, b.height) == (9, 5)
    assert b.center == pytest.approx((19.5, 11.5), abs=0.5)


@pytest.mark.slow
@pytest.mark.parametrize("mode", list(MaskMode))
def test_field_equals_per_location_posteriors(model, mode):
    """field() (all cells batched) == posteriors() at sampled cells, one at a time; rows sum to 1."""
    torch.manual_seed(4)
    x = torch.randn(5, 48, 64)
    h = Hallucinator(model, x, Box(20, 10, 36, 26), mode, batch=13)
    field = h.field()
    assert field.shape == (6, 6, 8)
    assert torch.allclose(field.sum(0), torch.ones(6, 8), atol=1e-5)
    cells = torch.tensor([[0, 0], [7, 5], [3, 2]])
    for u, v in cells.tolist():
        p = h.posteriors(torch.tensor([[u, v]]))[0]
        assert torch.allclose(p, field[:, v, u], atol=1e-5)


def test_fixed_mode_equals_manual_forward(model):
    """FIXED: posterior == head(features(x) + M_s) computed by hand."""
    torch.manual_seed(5)
    x = torch.randn(5, 48, 64)
    box = Box(20, 10, 36, 26)
    h = Hallucinator(model, x, box, MaskMode.FIXED)
    with torch.no_grad():
        m = model.features(x[None])[0]
        s = cut_slice(m, box)
        manual = torch.softmax(model.head(implant_one(m, s, 2, 4)[None]), 1)[0]
    assert torch.allclose(h.posteriors(torch.tensor([[2, 4]]))[0], manual, atol=1e-6)


def test_two_stream_follow_field_reuses_the_image_stream_and_equals_the_full_forward():
    """A DualRelNet's ImageNet stream reads the RGB only: computed once per image, the FOLLOW posterior
    is still head(features(input with the subject mask moved) + M_s), with the full `features` pass."""
    from assistant.models.relnet import DualRelNet

    torch.manual_seed(6)
    dual = DualRelNet(RelNetConfig(width=64, height=48, base_width=8, backbone="resnet18_lite0")).eval()
    x = torch.randn(5, 48, 64)
    box = Box(20, 10, 36, 26)
    h = Hallucinator(dual, x, box, MaskMode.FOLLOW)
    assert h.image_stream is not None
    with torch.no_grad():
        real = dual.features(x[None])[0]
        s = cut_slice(real, box)
        moved = x.clone()
        moved[4] = torch.from_numpy(attention_mask(moved_box(box, (2, 4), 64, 48), dual.config))
        manual = torch.softmax(dual.head(implant_one(dual.features(moved[None])[0], s, 2, 4)[None]), 1)[0]
    assert torch.allclose(h.posteriors(torch.tensor([[2, 4]]))[0], manual, atol=1e-5)
