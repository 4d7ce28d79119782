"""Spatial-RelNet's losses, examples and training loop (tiny networks, a tiny generated dataset)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from assistant.dataset.format import Dataset
from assistant.dataset.generate import GenerationRequest, generate_dataset
from assistant.errors import UsageError
from assistant.models.checkpoint import save_checkpoint
from assistant.models.relnet import RelNet, RelNetConfig
from assistant.models.spatial_relnet import SpatialRelNet, SpatialRelNetConfig, widen_state_dict
from assistant.models.spatial_weights import load_spatial_relnet
from assistant.relation import Relation
from assistant.training.spatial_examples import SpatialExamples
from assistant.training.spatial_loss import (dense_loss, sample_pixels, sampled_loss, sobel_penalty,
                                             teacher_targets)
from assistant.training.spatial_training import SpatialTrainConfig, train_spatial
from assistant.training.teacher_cache import CacheRequest, TeacherCache, build_teacher_cache

TINY = dict(width=64, height=48, width_multiplier=0.25)


@pytest.fixture(scope="module")
def cached_set(tmp_path_factory) -> tuple[Path, Path]:
    """A 3-scene dataset and a teacher cache of it made by a tiny random RelNet."""
    root = tmp_path_factory.mktemp("spatial")
    data = root / "data"
    generate_dataset(GenerationRequest(out=data, split="train", scenes=3, views=2, seed=5, workers=1, width=96,
                                       height=72), progress=False)
    torch.manual_seed(0)
    relnet = RelNet(RelNetConfig(width=64, height=48, base_width=8)).eval()
    checkpoint = root / "relnet.pt"
    save_checkpoint(checkpoint, {"config": relnet.config.to_json(), "model": relnet.state_dict(), "step": 1})
    build_teacher_cache(CacheRequest(data=data, checkpoint=checkpoint, out=root / "cache", pairs_per_image=2,
                                     threads=1), progress=False)
    return data, root / "cache"


def test_sampled_loss_is_zero_when_the_maps_equal_the_teacher():
    torch.manual_seed(0)
    targets = torch.rand(2, 6, 12, 16)
    assert float(sampled_loss(targets, targets)) == 0.0
    assert float(dense_loss(targets, targets)) == 0.0
    assert float(sampled_loss(targets * 0.5, targets)) > 0.0


def test_samples_come_from_where_the_map_is():
    maps = torch.zeros(1, 6, 10, 10)
    maps[0, 2, 3, 7] = 1.0  # all of "right" at one pixel
    picks = sample_pixels(maps, 20, torch.Generator().manual_seed(0))
    right = picks[0, 2 * 20:3 * 20]
    assert (right == 3 * 10 + 7).all()
    mixed = sample_pixels(maps, 2000, torch.Generator().manual_seed(0), uniform_mix=0.5)[0, 2 * 2000:3 * 2000]
    assert 0.4 < float((mixed == 37).float().mean()) < 0.6  # half the samples now uniform


def test_sampled_loss_uses_all_six_channels_at_each_sample():
    maps = torch.zeros(1, 6, 4, 4)
    targets = torch.zeros(1, 6, 4, 4)
    targets[0, 5] = 1.0  # the teacher says "on top" everywhere; the maps say nothing
    # every sampled pixel contributes (0 - 1)^2 from channel 5 only: the loss is exactly 1
    assert float(sampled_loss(maps, targets, 20, torch.Generator().manual_seed(1))) == pytest.approx(1.0)


def test_sobel_penalty_is_zero_on_flat_maps_and_grows_with_edges():
    assert float(sobel_penalty(torch.full((1, 6, 8, 8), 0.3))) == pytest.approx(0.0, abs=1e-12)
    step = torch.zeros(1, 6, 8, 8)
    step[..., 4:] = 1.0
    ramp = torch.linspace(0, 1, 8).expand(1, 6, 8, 8).contiguous()
    assert float(sobel_penalty(step)) > float(sobel_penalty(ramp)) > 0.0
    maps = torch.rand(1, 6, 8, 8, requires_grad=True)
    sobel_penalty(maps).backward()
    assert (maps.grad != 0).float().mean() > 0.9  # the gradient reaches (nearly) every pixel


def test_teacher_targets_put_the_field_at_the_cell_centres():
    """Cell (u, v)'s value sits at pixel ((u + 0.5) * 8 - 0.5, (v + 0.5) * 8 - 0.5): a field linear in the
    cell coordinates upsamples to the same linear function of the pixel's cell coordinate, exactly."""
    v, u = torch.meshgrid(torch.arange(3.0), torch.arange(4.0), indexing="ij")
    field = torch.stack([0.1 * u + 0.05 * v + 0.01 * c for c in range(6)])[None]
    up = teacher_targets(field, 24, 32)
    y, x = torch.meshgrid(torch.arange(24.0), torch.arange(32.0), indexing="ij")
    cu, cv = (x + 0.5) / 8 - 0.5, (y + 0.5) / 8 - 0.5
    inside = (cu >= 0) & (cu <= 3) & (cv >= 0) & (cv <= 2)
    for c in range(6):
        assert torch.allclose(up[0, c][inside], (0.1 * cu + 0.05 * cv + 0.01 * c)[inside], atol=1e-6)


def test_examples_flip_mirrors_the_field_and_swaps_left_and_right(cached_set):
    data, cache_dir = cached_set
    examples = SpatialExamples(Dataset(data), TeacherCache(cache_dir), SpatialRelNetConfig(**TINY))
    cache = TeacherCache(cache_dir)
    assert len(examples) == len(cache.entries()) > 0
    x, field = examples.encode(0)
    assert x.shape == (4, 48, 64) and field.shape == (6, 6, 8)
    flipped = None
    for seed in range(20):
        rng = np.random.default_rng(seed)
        if rng.random() < 0.5:
            flipped, _ = examples.encode(0, np.random.default_rng(seed))
            break
    assert flipped is not None
    xf, ff = examples.encode(0, np.random.default_rng(seed))
    left, right = Relation.LEFT.channel, Relation.RIGHT.channel
    assert np.allclose(ff[left], field[right][:, ::-1]) and np.allclose(ff[right], field[left][:, ::-1])
    assert np.allclose(ff[Relation.BEHIND.channel], field[Relation.BEHIND.channel][:, ::-1])
    assert torch.allclose(xf[3], x[3].flip(-1), atol=1e-5)  # the reference mask is mirrored too


def test_a_teacher_at_another_input_size_teaches_a_learner_at_its_own(cached_set):
    """The cache's 8 x 6 grid (a 64 x 48 teacher) supervises a 96 x 72 learner: the field is read between
    the same cell centres of the same image, whatever either network's input size."""
    data, cache_dir = cached_set
    cache = TeacherCache(cache_dir)
    examples = SpatialExamples(Dataset(data), cache, SpatialRelNetConfig(**{**TINY, "width": 96, "height": 72}))
    x, field = examples.encode(0)
    assert x.shape == (4, 72, 96) and field.shape == (6, 6, 8)
    image_id, reference, subject = cache.entries()[0]
    assert np.allclose(field, cache.field(image_id, reference, subject).astype(np.float32))
    targets = teacher_targets(torch.from_numpy(field)[None], 72, 96)[0]
    assert targets.shape == (6, 72, 96)
    # at 96 x 72 the cells are 12 px: the centre of cell (row 2, column 3) is the corner of pixels 29-30 x 41-42
    assert torch.allclose(targets[:, 29:31, 41:43].mean(dim=(1, 2)), torch.from_numpy(field[:, 2, 3]), atol=3e-3)


@pytest.mark.slow
def test_a_few_steps_reduce_the_loss_and_resume_continues_exactly(tmp_path, cached_set):
    data, cache_dir = cached_set
    config = SpatialTrainConfig(data=str(data), cache=str(cache_dir), out=str(tmp_path / "a"), val=str(data),
                                val_cache=str(cache_dir), steps=40, batch=4, lr=3e-3, checkpoint_every=20,
                                threads=1, augment=False, **{k: v for k, v in TINY.items()})
    result = train_spatial(config, progress=False)
    first, last = result.metrics[0]["val_dense_mse"], result.metrics[-1]["val_dense_mse"]
    assert result.step == 40 and last < first
    # an interrupted run resumed equals the uninterrupted one
    split = replace(config, out=str(tmp_path / "b"))
    train_spatial(split, progress=False, stop_at=20)
    resumed = train_spatial(split, resume=True, progress=False)
    assert resumed.metrics[-1]["val_dense_mse"] == pytest.approx(last, rel=1e-5)
    with pytest.raises(UsageError, match="already holds"):
        train_spatial(config, progress=False)
    with pytest.raises(UsageError, match="other settings"):
        train_spatial(replace(config, loss="dense"), resume=True, progress=False)


@pytest.mark.slow
def test_dense_ablation_trains_too(tmp_path, cached_set):
    data, cache_dir = cached_set
    config = SpatialTrainConfig(data=str(data), cache=str(cache_dir), out=str(tmp_path / "d"), val=str(data),
                                val_cache=str(cache_dir), loss="dense", steps=30, batch=4, lr=3e-3,
                                checkpoint_every=10, threads=1, augment=False, **TINY)
    result = train_spatial(config, progress=False)
    assert result.metrics[-1]["val_dense_mse"] < result.metrics[0]["val_dense_mse"]


def test_config_refusals():
    with pytest.raises(UsageError, match="--loss"):
        SpatialTrainConfig(data="d", cache="c", out="o", loss="l1")
    with pytest.raises(UsageError, match="--backbone"):
        SpatialTrainConfig(data="d", cache="c", out="o", backbone="resnet18")
    with pytest.raises(UsageError, match="--pretrained-lr-scale"):
        SpatialTrainConfig(data="d", cache="c", out="o", pretrained_lr_scale=0)
    with pytest.raises(UsageError, match="--batch"):
        SpatialTrainConfig(data="d", cache="c", out="o", batch=0)


def test_init_starts_from_another_run_and_refuses_a_foreign_shape(tmp_path, cached_set):
    data, cache_dir = cached_set
    base = SpatialTrainConfig(data=str(data), cache=str(cache_dir), out=str(tmp_path / "base"), val=str(data),
                              val_cache=str(cache_dir), steps=3, batch=4, lr=3e-3, checkpoint_every=3, threads=1,
                              augment=False, **TINY)
    trained = train_spatial(base, progress=False)
    # one step at a negligible learning rate: the weights are the trained run's (Adam moves each by ~lr)
    carried = train_spatial(replace(base, out=str(tmp_path / "carried"), init=trained.checkpoint, steps=1,
                                    lr=1e-9, checkpoint_every=1), progress=False)
    fresh = train_spatial(replace(base, out=str(tmp_path / "fresh"), steps=1, lr=1e-9, checkpoint_every=1),
                          progress=False)
    source = dict(load_spatial_relnet(Path(trained.checkpoint))[0].named_parameters())
    for run, same in ((carried, True), (fresh, False)):
        params = dict(load_spatial_relnet(Path(run.checkpoint))[0].named_parameters())
        gaps = [float((params[name] - value).detach().abs().max()) for name, value in source.items()]
        assert (max(gaps) < 1e-6) == same, (run.checkpoint, max(gaps))
    with pytest.raises(UsageError, match="--init .*config"):
        train_spatial(replace(base, out=str(tmp_path / "wide"), init=trained.checkpoint, width_multiplier=0.5),
                      progress=False)
    with pytest.raises(UsageError, match="--init"):
        train_spatial(replace(base, out=str(tmp_path / "missing"), init=str(tmp_path / "none.pt")), progress=False)
    with pytest.raises(UsageError, match="other settings.*init"):
        train_spatial(replace(base, init=trained.checkpoint, steps=4), resume=True, progress=False)


def test_an_imagenet_run_widens_a_fast_scnn_init_and_keeps_its_maps(tmp_path, cached_set):
    """--backbone fast_scnn_lite0 --init PLAIN: the run starts from the plain network widened (the
    maps it computes are pinned in test_spatial_relnet), the stream from the ImageNet weights, and
    the stream learns at pretrained_lr_scale x lr."""
    data, cache_dir = cached_set
    base = SpatialTrainConfig(data=str(data), cache=str(cache_dir), out=str(tmp_path / "plain"), steps=2, batch=4,
                              lr=3e-3, checkpoint_every=2, threads=1, augment=False, **TINY)
    plain = train_spatial(base, progress=False)
    wide_config = replace(base, out=str(tmp_path / "wide"), init=plain.checkpoint, backbone="fast_scnn_lite0",
                          pretrained_lr_scale=0.1, steps=1, lr=1e-9, checkpoint_every=1)
    wide = train_spatial(wide_config, progress=False)
    before, _ = load_spatial_relnet(Path(plain.checkpoint))
    after, _ = load_spatial_relnet(Path(wide.checkpoint))
    assert after.config.backbone == "fast_scnn_lite0"
    # one step at a negligible learning rate: the parameters are the widened plain run's
    widened = widen_state_dict(before.state_dict(), after)
    gaps = {name: float((p.detach() - widened[name]).abs().max()) for name, p in after.named_parameters()}
    assert max(gaps.values()) < 1e-6, max(gaps.items(), key=lambda item: item[1])
    reference = SpatialRelNet(after.config)
    reference.load_imagenet()
    stream = {k: v for k, v in reference.state_dict().items() if k.startswith("imagenet_") and "weight" in k}
    assert stream and all(torch.allclose(after.state_dict()[k], v, atol=1e-6) for k, v in stream.items())
    groups = torch.load(Path(wide.checkpoint), map_location="cpu", weights_only=False)["optimizer"]["param_groups"]
    assert [g["lr"] for g in groups] == pytest.approx([1e-9, 1e-10])
