"""Spatial-RelNet: shapes, sigmoid head, gradients, config, input encoding, runtime path, overfitting."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from assistant.models.efficientnet_lite import EfficientNetLite0, load_imagenet
from assistant.models.relnet import RelNetConfig
from assistant.models.relnet_input import rgb_channels
from assistant.models.spatial_bench import bench_spatial
from assistant.models.spatial_relnet import (CHANNELS, SpatialRelNet, SpatialRelNetConfig, encode_input, parameter_count,
                                             predict_maps, widen_state_dict)
from assistant.perception.boxes import Box
from assistant.relation import Relation

TINY = dict(width_multiplier=0.125, dropout=0.0)


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny nets gain nothing from threads; on a loaded machine two OpenMP threads run ~30x slower."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def tiny(width: int = 64, height: int = 48, **overrides) -> SpatialRelNet:
    torch.manual_seed(0)
    return SpatialRelNet(SpatialRelNetConfig(width=width, height=height, **{**TINY, **overrides}))


@pytest.mark.parametrize("width, height", [(128, 96), (160, 120), (64, 48)])
def test_output_shape_and_range(width, height):
    """Six maps at the input resolution, all in [0, 1]; one set of weights serves every size (the
    pyramid bins clamp to the 4x3 / 5x4 / 2x2 stride-32 map instead of changing the channel count)."""
    model = tiny().eval()
    x = torch.randn(2, len(CHANNELS), height, width)
    with torch.inference_mode():
        out = model(x)
    assert out.shape == (2, len(Relation), height, width)
    assert out.min() >= 0.0 and out.max() <= 1.0
    assert torch.isfinite(out).all()


def test_forward_is_sigmoid_of_logits():
    """forward(x) == sigmoid(logits(x)) (eval mode); logits are unbounded scores."""
    model = tiny().eval()
    x = torch.randn(1, 4, 48, 64)
    with torch.inference_mode():
        logits = model.logits(x)
        assert torch.allclose(model(x), torch.sigmoid(logits))
    assert logits.shape == (1, 6, 48, 64)


def test_untrained_maps_are_near_half():
    """The last bias starts at 0, so the logits of an untrained net are centred around 0."""
    model = tiny().eval()
    with torch.inference_mode():
        out = model(torch.randn(1, 4, 48, 64))
    assert 0.2 < float(out.mean()) < 0.8


def test_gradients_reach_first_conv():
    """A loss on one map sends a non-zero gradient to the first convolution's weights."""
    model = tiny().train()
    x = torch.randn(2, 4, 48, 64)
    model(x)[:, Relation.LEFT.channel].mean().backward()
    grad = model.downsample[0][0].weight.grad
    assert grad is not None and grad.abs().sum() > 0
    assert model.downsample[0][0].in_channels == len(CHANNELS)


def test_batch_of_one_trains():
    """Batch size 1 works in training mode (the 1x1 pyramid bin has no BatchNorm)."""
    model = tiny().train()
    model(torch.randn(1, 4, 48, 64)).mean().backward()


def test_default_size_and_widths():
    """Default: Fast-SCNN's widths (32/48/64, 64/96/128, 128 fused), 128x96 input, 1.0-1.2 M parameters."""
    cfg = SpatialRelNetConfig()
    assert (cfg.width, cfg.height) == (128, 96)
    assert cfg.downsample_widths == (32, 48, 64) and cfg.block_widths == (64, 96, 128) and cfg.fused_width == 128
    model = SpatialRelNet(cfg)
    assert 1.0e6 < parameter_count(model) < 1.2e6
    assert parameter_count(tiny()) < 50_000


def test_config_json_round_trip():
    """to_json survives JSON (tuples become lists) and from_json restores an equal config."""
    cfg = SpatialRelNetConfig(width=160, height=120, block_channels=(8, 16, 24), pyramid_bins=(1, 2), width_multiplier=0.5)
    back = SpatialRelNetConfig.from_json(json.loads(json.dumps(cfg.to_json())))
    assert back == cfg
    assert isinstance(back.block_channels, tuple)
    assert SpatialRelNet(back).config.block_widths == (4, 8, 12)


@pytest.mark.parametrize("field, value", [
    ("width", 100), ("height", 16), ("width", 128.0), ("downsample_channels", (32, 48)),
    ("block_channels", (64, 0, 128)), ("block_repeats", (3, 3, 3, 3)), ("pyramid_bins", ()),
    ("expansion", 0), ("fused_channels", -1), ("fusion_dilation", 0), ("dropout", 1.0), ("width_multiplier", 0.0),
    ("backbone", "resnet18"),
])
def test_config_validation_names_the_field(field, value):
    """Each invalid value is a ValueError whose message names the offending field."""
    with pytest.raises(ValueError, match=f"SpatialRelNetConfig.{field}"):
        SpatialRelNetConfig(**{field: value})


def test_imagenet_stream_adds_lite0_stage3_features_to_the_skip():
    """fast_scnn_lite0: the stride-8 skip holds learning-to-downsample's channels, then Lite0's
    ImageNet stage-3 output over the RGB alone (the mask does not enter it)."""
    model = tiny(backbone="fast_scnn_lite0")
    model.load_imagenet()
    model.eval()
    reference = EfficientNetLite0()
    load_imagenet(reference)
    reference.eval()
    torch.manual_seed(1)
    x = torch.randn(2, len(CHANNELS), 48, 64)
    d3 = model.config.downsample_widths[-1]
    with torch.no_grad():
        skip = model.skip_features(x)
        assert skip.shape == (2, d3 + 40, 6, 8)
        assert torch.allclose(skip[:, d3:], reference.run_blocks(reference.stem(x[:, :3]), 0, 5))
        moved_mask = x.clone()
        moved_mask[:, 3] = torch.randn(2, 48, 64)
        assert torch.equal(model.skip_features(moved_mask)[:, d3:], skip[:, d3:])
        assert model(x).shape == (2, 6, 48, 64)
    pretrained, new = model.parameter_groups()
    assert {id(p) for p in pretrained}.isdisjoint(id(p) for p in new)
    assert len(pretrained) + len(new) == len(list(model.parameters()))
    assert tiny().parameter_groups()[0] == []
    with pytest.raises(ValueError, match="no ImageNet stream"):
        tiny().load_imagenet()


def test_widened_network_computes_the_maps_of_the_plain_one():
    """widen_state_dict: zero weights on the ImageNet channels, so the maps are unchanged until training moves them."""
    plain = tiny().eval()
    for p in plain.parameters():  # weights far from init, so a wrong carry-over shows
        p.data.add_(0.1 * torch.randn_like(p))
    wide = tiny(backbone="fast_scnn_lite0")
    wide.load_imagenet()
    wide.load_state_dict(widen_state_dict(plain.state_dict(), wide))
    wide.eval()
    torch.manual_seed(3)
    x = torch.randn(2, len(CHANNELS), 48, 64)
    with torch.no_grad():
        assert torch.allclose(wide.logits(x), plain.logits(x), atol=1e-5)
        assert float(wide.skip_features(x)[:, -40:].abs().max()) > 0  # the ImageNet stream does run
    with pytest.raises(ValueError, match="not this network"):
        widen_state_dict(tiny(width_multiplier=0.25).state_dict() | {"extra": torch.zeros(1)}, wide)
    with pytest.raises(ValueError, match="shape"):
        widen_state_dict(tiny(width_multiplier=0.25).state_dict(), wide)


def test_from_json_rejects_unknown_fields():
    with pytest.raises(ValueError, match="base_width"):
        SpatialRelNetConfig.from_json({"width": 128, "base_width": 8})


def test_encode_input_channels():
    """(4, H, W): RelNet's normalised RGB, then a Gaussian reference mask peaking (=1) at the box centre."""
    cfg = SpatialRelNetConfig(width=64, height=48, **TINY)
    rgb = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    box = Box(10, 20, 21, 31)  # centre (15, 25)
    x = encode_input(rgb, box, cfg)
    assert x.shape == (4, 48, 64) and x.dtype == torch.float32
    expected_rgb = rgb_channels(rgb, RelNetConfig(variant="full", width=64, height=48))
    assert np.allclose(x[:3].numpy(), expected_rgb)
    mask = x[3].numpy()
    v, u = np.unravel_index(mask.argmax(), mask.shape)
    assert (u, v) == (15, 25)
    assert mask.max() == pytest.approx(1.0) and mask[0, 63] < 0.01


def test_encode_input_rejects_wrong_size():
    with pytest.raises(ValueError, match="resize"):
        encode_input(np.zeros((240, 320, 3), np.uint8), Box(0, 0, 5, 5), SpatialRelNetConfig(width=64, height=48))


def test_predict_maps_camera_resolution():
    """predict_maps gives float32 (6, Hc, Wc) maps in [0, 1] and leaves the model's mode as it was;
    at camera == input size it is exactly the network's output."""
    model = tiny().train()
    rng = np.random.default_rng(1)
    camera = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    maps = predict_maps(model, camera, Box(100, 80, 180, 140))
    assert maps.shape == (len(Relation), 240, 320) and maps.dtype == np.float32
    assert maps.min() >= 0.0 and maps.max() <= 1.0
    assert model.training

    small = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    box = Box(20, 10, 30, 25)
    model.eval()
    with torch.inference_mode():
        direct = model(encode_input(small, box, model.config)[None])[0].numpy()
    assert np.allclose(predict_maps(model, small, box), direct, atol=1e-6)


def test_overfits_a_fixed_target():
    """A few Adam steps drive the maps towards a fixed target (right relation: the right half of
    the image), so the whole network is trainable end to end."""
    model = tiny().train()
    torch.manual_seed(1)
    x = torch.randn(2, 4, 48, 64)
    target = torch.zeros(2, 6, 48, 64)
    target[:, Relation.RIGHT.channel, :, 32:] = 1.0
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for _ in range(40):
        optimizer.zero_grad()
        loss = torch.nn.functional.mse_loss(model(x), target)
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.25 * losses[0]
    assert losses[-1] < 0.05


def test_bench_spatial_report():
    """bench_spatial reports median/p90 per stage and the total, and forward throughput at batch 1 and 8."""
    model = tiny()
    report = bench_spatial(model, camera_width=128, camera_height=96, repeats=2, threads=1)
    assert set(report["stages"]) == {"resize", "encode", "forward", "upsample", "total"}
    for stage in report["stages"].values():
        assert 0 < stage["median_ms"] <= stage["p90_ms"] + 1e-9
    assert set(report["throughput_images_per_s"]) == {"batch_1", "batch_8"}
    assert all(v > 0 for v in report["throughput_images_per_s"].values())
    assert report["input_size"] == [64, 48] and report["camera_size"] == [128, 96]
    assert model.training  # mode restored
