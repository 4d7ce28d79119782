"""RelNet: shapes, the features/head split, the variants' input encoding, torchvision init, checkpoints."""

from __future__ import annotations

import pytest
import torch

from assistant.errors import UsageError
from assistant.models.checkpoint import export_weights, load_relnet, save_checkpoint
from assistant.models.relnet import CHANNELS, VARIANTS, RelNet, RelNetConfig, load_torchvision_init
from assistant.models.relnet_input import encode, scale_box
from assistant.perception.boxes import Box
from assistant.relation import Relation
import numpy as np

TINY = dict(width=64, height=48, base_width=8)


def test_shapes_and_split():
    """features() is the stride-8, 2*base-channel map; head(features(x)) == forward(x); 6 logits."""
    torch.manual_seed(0)
    model = RelNet(RelNetConfig(**TINY)).eval()
    x = torch.randn(3, len(CHANNELS), 48, 64)
    m = model.features(x)
    assert m.shape == (3, 16, 6, 8)
    assert model.config.feature_size == (6, 8)
    out = model(x)
    assert out.shape == (3, len(Relation))
    assert torch.allclose(model.head(m), out)


def test_full_size_is_resnet18():
    """The default network has ResNet-18's 128-channel conv3_x and ~11.2 M parameters."""
    model = RelNet()
    assert model.layer2[0].conv1.out_channels == 128
    n = sum(p.numel() for p in model.parameters())
    assert 11.0e6 < n < 11.4e6


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_variant_encoding(variant):
    """masks_only zeroes the image channels, image_binary has 0/1 box masks, full has Gaussian masks."""
    cfg = RelNetConfig(variant=variant, **{k: TINY[k] for k in ("width", "height")})
    rgb = np.full((48, 64, 3), 200, np.uint8)
    x = encode(rgb, Box(5, 5, 20, 20), Box(30, 10, 40, 30), cfg)
    assert x.shape == (5, 48, 64)
    assert (x[:3].abs().sum() == 0) == (variant == "masks_only")
    masks = set(np.unique(x[3:].numpy()).tolist())
    assert (masks <= {0.0, 1.0}) == (variant == "image_binary")


def test_scale_box_never_vanishes():
    """A box scaled down keeps at least one pixel and stays in the image."""
    b = scale_box(Box(318, 238, 320, 240), 0.1, 0.1, 32, 24)
    assert 0 <= b.u0 < b.u1 <= 32 and 0 <= b.v0 < b.v1 <= 24


def test_torchvision_init_extends_conv1():
    """A torchvision-layout state dict loads; conv1's mask channels get the mean RGB filter; fc is skipped."""
    source = RelNet(RelNetConfig(**TINY))
    state = {k: v for k, v in source.state_dict().items() if not k.startswith("fc.")}
    state["conv1.weight"] = state["conv1.weight"][:, :3].clone()
    state["fc.weight"] = torch.zeros(1000, 64)
    target = RelNet(RelNetConfig(**TINY))
    skipped = load_torchvision_init(target, state)
    assert skipped == ["fc.weight"]
    w = target.conv1.weight
    assert torch.equal(w[:, :3], state["conv1.weight"])
    assert torch.allclose(w[:, 3], state["conv1.weight"].mean(1))
    assert torch.equal(target.layer3[1].conv2.weight, source.layer3[1].conv2.weight)


def test_checkpoint_round_trip_and_refusals(tmp_path):
    """Saved weights load back equal (also as float16 export); wrong files give a UsageError naming the problem."""
    model = RelNet(RelNetConfig(**TINY))
    path = tmp_path / "c.pt"
    save_checkpoint(path, {"config": model.config.to_json(), "model": model.state_dict(), "step": 7})
    loaded, meta = load_relnet(path)
    assert meta["step"] == 7 and loaded.config == model.config
    assert all(torch.equal(a, b) for a, b in zip(loaded.state_dict().values(), model.state_dict().values()))
    export_weights(path, tmp_path / "w.pt", half=True)
    half, _ = load_relnet(tmp_path / "w.pt")
    assert torch.allclose(half.conv1.weight, model.conv1.weight, atol=1e-2)

    with pytest.raises(UsageError, match="does not exist"):
        load_relnet(tmp_path / "missing.pt")
    torch.save({"format": "something-else/9"}, tmp_path / "other.pt")
    with pytest.raises(UsageError, match="format"):
        load_relnet(tmp_path / "other.pt")
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    with pytest.raises(UsageError, match="not a readable checkpoint"):
        load_relnet(tmp_path / "junk.pt")
    bad = dict(model.config.to_json(), base_width=16)
    save_checkpoint(tmp_path / "bad.pt", {"config": bad, "model": model.state_dict()})
    with pytest.raises(UsageError, match="do not fit"):
        load_relnet(tmp_path / "bad.pt")


def test_binary_mask_of_a_box_partly_outside_is_clipped():
    """A hallucinated box reaching past the border marks only its visible part (no wrap-around)."""
    from assistant.models.relnet_input import attention_mask

    cfg = RelNetConfig(variant="image_binary", width=64, height=48)
    m = attention_mask(Box(-5, -3, 4, 6), cfg)
    assert m.sum() == 4 * 6 and m[:6, :4].all()
    assert attention_mask(Box(-20, -20, -10, -10), cfg).sum() == 0
