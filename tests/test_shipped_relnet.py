"""The shipped RelNet file: weights only, float16, the ImageNet two-stream network, and it classifies.

`assistant eval relnet --data DIR` without `--relnet-weights` reads this file (README, Table I).
The accuracy check runs it on freshly generated scenes of seen object types at the input size it
was trained at; far above chance (1/6) is what a working file gives, a broken export or a wrong
channel order gives chance.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from assistant.cli import main
from assistant.dataset.generate import GenerationRequest, generate_dataset
from assistant.models.checkpoint import SHIPPED_RELNET, load_relnet, safe_load


def test_the_shipped_relnet_is_a_float16_weights_only_file_with_a_card():
    assert SHIPPED_RELNET.is_file(), "assistant/models/weights/relnet.pt is missing (see RELNET_CARD.md)"
    raw = safe_load(SHIPPED_RELNET)
    assert "optimizer" not in raw and "rng" not in raw, "a weights-only export carries no training state"
    floats = [t for t in raw["model"].values() if t.is_floating_point()]
    assert floats and all(t.dtype == torch.float16 for t in floats)
    assert SHIPPED_RELNET.stat().st_size < 25_000_000
    assert (SHIPPED_RELNET.parent / "RELNET_CARD.md").exists()
    model, meta = load_relnet()
    assert model.config.backbone == "resnet18_lite0" and meta["step"] > 0
    assert all(p.dtype == torch.float32 for p in model.parameters()), "computed in float32"


@pytest.mark.slow
def test_eval_relnet_without_weights_classifies_new_scenes(tmp_path: Path, capsys):
    data = tmp_path / "scenes"
    generate_dataset(GenerationRequest(out=data, split="val", scenes=4, views=1, seed=23, workers=1), progress=False)
    assert main(["eval", "relnet", "--data", str(data), "--json", "--quiet"]) == 0
    result = json.loads(capsys.readouterr().out)["results"][0]
    assert result["checkpoint"] == str(SHIPPED_RELNET)
    assert sum(result["counts"].values()) >= 20
    assert result["pooled"] >= 0.6, result
