"""Spatial-RelNet weight files: export, load, and clear refusals."""

from __future__ import annotations

import pytest
import torch

from assistant.errors import UsageError
from assistant.models.checkpoint import save_checkpoint
from assistant.models.spatial_relnet import SpatialRelNet, SpatialRelNetConfig
from assistant.models.spatial_weights import SPATIAL_CHECKPOINT_FORMAT, export_spatial, load_spatial_relnet


def test_export_halves_and_loads_back_the_same_maps(tmp_path):
    torch.manual_seed(0)
    model = SpatialRelNet(SpatialRelNetConfig(width=64, height=48, width_multiplier=0.25)).eval()
    ckpt = tmp_path / "train.pt"
    save_checkpoint(ckpt, {"config": model.config.to_json(), "model": model.state_dict(), "step": 9,
                           "optimizer": {}, "rng": {}}, SPATIAL_CHECKPOINT_FORMAT)
    out = export_spatial(ckpt, tmp_path / "w.pt", extra={"card": "test"})
    loaded, meta = load_spatial_relnet(out)
    assert meta["step"] == 9 and meta["card"] == "test" and "optimizer" not in meta
    assert all(v.dtype == torch.float32 for v in loaded.state_dict().values() if v.is_floating_point())
    x = torch.rand(1, 4, 48, 64)
    with torch.inference_mode():
        assert torch.allclose(loaded(x), model(x), atol=2e-3)  # float16 storage, float32 compute


def test_refusals_name_the_fix(tmp_path):
    with pytest.raises(UsageError, match="does not exist; train one with: assistant train spatial"):
        load_spatial_relnet(tmp_path / "missing.pt")
    other = tmp_path / "relnet.pt"
    save_checkpoint(other, {"config": {}, "model": {}})  # a RelNet-format file
    with pytest.raises(UsageError, match="format 'assistant-relnet-checkpoint/1'.*retrain with: assistant train spatial"):
        load_spatial_relnet(other)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(UsageError, match="not a readable checkpoint"):
        load_spatial_relnet(tmp_path / "junk.pt")
    bad = tmp_path / "bad.pt"
    small = SpatialRelNet(SpatialRelNetConfig(width=64, height=48, width_multiplier=0.25))
    save_checkpoint(bad, {"config": SpatialRelNetConfig(width=64, height=48).to_json(), "model": small.state_dict()},
                    SPATIAL_CHECKPOINT_FORMAT)
    with pytest.raises(UsageError, match="do not fit"):
        load_spatial_relnet(bad)
