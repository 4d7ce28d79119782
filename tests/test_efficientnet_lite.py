"""EfficientNet-Lite0 and the RelNet built on it: the ImageNet weights load and behave as published."""

from __future__ import annotations

import contextlib
import io

import pytest
import torch

from assistant.models.efficientnet_lite import EfficientNetLite0, imagenet_weights_path, load_imagenet
from assistant.models.relnet import LiteRelNet, RelNetConfig, build_relnet


@pytest.fixture(scope="module")
def lite0() -> EfficientNetLite0:
    model = EfficientNetLite0()
    load_imagenet(model)
    return model.eval()


@pytest.mark.slow
def test_logits_equal_the_reference_implementation(lite0):
    """Our module is the network the state dict was trained as: same logits as efficientnet-lite-pytorch."""
    reference_package = pytest.importorskip("efficientnet_lite_pytorch")
    with contextlib.redirect_stdout(io.StringIO()):  # the reference loader prints on stdout
        reference = reference_package.EfficientNet.from_pretrained(
            "efficientnet-lite0", weights_path=str(imagenet_weights_path())).eval()
    torch.manual_seed(0)
    for shape in ((2, 3, 224, 224), (1, 3, 96, 128)):
        x = torch.randn(shape)
        with torch.no_grad():
            assert torch.allclose(lite0(x), reference(x), atol=1e-5)


def test_a_foreign_state_dict_is_refused_by_key(tmp_path):
    """Strict loading: a file with other keys fails naming them, instead of half-loading."""
    path = tmp_path / "foreign.pth"
    torch.save({"conv1.weight": torch.zeros(64, 3, 7, 7)}, path)
    with pytest.raises(RuntimeError, match="Missing key"):
        load_imagenet(EfficientNetLite0(), path)


@pytest.mark.slow
def test_lite_relnet_starts_as_imagenet_on_the_image():
    """The zero-initialised mask stem leaves the pretrained features untouched at step 0."""
    model = build_relnet(RelNetConfig(backbone="efficientnet_lite0"))
    assert isinstance(model, LiteRelNet)
    model.load_imagenet()
    model.eval()
    torch.manual_seed(1)
    x = torch.randn(2, 5, 96, 128)
    masks_changed = x.clone()
    masks_changed[:, 3:] = torch.rand(2, 2, 96, 128)
    with torch.no_grad():
        assert torch.equal(model.features(x), model.features(masks_changed))
        features = model.features(x)
        assert features.shape == (2, RelNetConfig(backbone="efficientnet_lite0").feature_channels, 12, 16)
        assert torch.allclose(model.head(features), model(x))


@pytest.mark.slow
def test_lite_relnet_learns_from_the_masks():
    """Gradients reach the mask stem, so the masks can come to matter."""
    model = build_relnet(RelNetConfig(backbone="efficientnet_lite0"))
    x = torch.rand(4, 5, 96, 128)
    model(x).sum().backward()
    assert model.mask_stem.weight.grad is not None and model.mask_stem.weight.grad.abs().sum() > 0


def test_an_unknown_backbone_is_refused_by_name():
    with pytest.raises(ValueError, match="efficientnet_lite0"):
        RelNetConfig(backbone="vgg16")


@pytest.mark.parametrize("backbone", ["resnet18_lite0", "efficientnet_lite0"])
def test_imagenet_backbones_need_the_image(backbone, capsys, tmp_path):
    """Masks only blanks the RGB: an ImageNet stream over it is refused, on the command line with exit 2."""
    from assistant.cli import main

    with pytest.raises(ValueError, match="use backbone resnet18"):
        RelNetConfig(variant="masks_only", backbone=backbone)
    assert main(["train", "relnet", "--variant", "masks_only", "--backbone", backbone, "--data", str(tmp_path),
                 "--out", str(tmp_path / "run"), "--json"]) == 2
    assert "use --backbone resnet18" in capsys.readouterr().out


@pytest.mark.slow
def test_dual_relnet_carries_imagenet_features_into_the_implant_map():
    """resnet18_lite0: the stride-8 map holds the ResNet's channels and Lite0's ImageNet stage-3 output."""
    from assistant.models.relnet import DualRelNet

    config = RelNetConfig(backbone="resnet18_lite0", base_width=8)
    model = build_relnet(config)
    assert isinstance(model, DualRelNet)
    model.load_imagenet()
    model.eval()
    reference = EfficientNetLite0()
    load_imagenet(reference)
    reference.eval()
    torch.manual_seed(2)
    x = torch.randn(2, 5, 96, 128)
    with torch.no_grad():
        features = model.features(x)
        assert features.shape == (2, config.feature_channels, 12, 16) and config.feature_channels == 16 + 40
        imagenet = reference.run_blocks(reference.stem(x[:, :3]), 0, 5)
        assert torch.allclose(features[:, 16:], imagenet)
        assert torch.allclose(model.head(features), model(x))
    pretrained, new = model.parameter_groups()
    assert {id(p) for p in pretrained}.isdisjoint(id(p) for p in new)
    assert len(pretrained) + len(new) == len(list(model.parameters()))


def test_init_from_a_dual_relnet_loads_all_but_its_classifier():
    """`--init` with a two-stream RelNet's weights: both streams and layer3/4 load, the head's fc stays new."""
    from assistant.models.relnet import load_torchvision_init

    config = RelNetConfig(backbone="resnet18_lite0", base_width=8, width=64, height=48)
    torch.manual_seed(0)
    source = build_relnet(config)
    torch.manual_seed(1)
    target = build_relnet(config)
    fc_before = target.resnet.fc.weight.clone()
    skipped = load_torchvision_init(target, source.state_dict())
    assert skipped == ["resnet.fc.weight", "resnet.fc.bias"]
    assert torch.equal(target.resnet.fc.weight, fc_before)
    for name, value in source.state_dict().items():
        if ".fc." not in name:
            assert torch.equal(target.state_dict()[name], value), name


def test_init_from_another_backbone_is_refused():
    """A plain ResNet RelNet's weights share no names with the two-stream network: refused, not ignored."""
    from assistant.models.relnet import RelNet, load_torchvision_init

    plain = RelNet(RelNetConfig(base_width=8, width=64, height=48))
    dual = build_relnet(RelNetConfig(backbone="resnet18_lite0", base_width=8, width=64, height=48))
    with pytest.raises(ValueError, match="another --backbone"):
        load_torchvision_init(dual, plain.state_dict())
