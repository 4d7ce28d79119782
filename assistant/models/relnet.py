"""RelNet: the paper's auxiliary relation classifier (a ResNet-18 over RGB + two attention masks).

Input: a (B, 5, H, W) tensor = RGB (ImageNet-normalised) + reference attention mask + subject
attention mask (channel order fixed by `CHANNELS`). Output: six logits in `Relation` order,
plus a seventh, "no relation" (`NONE_CLASS`), when `RelNetConfig.none_class` is set.

The "no relation" class (an extension, not in the paper). The paper's RelNet only ever sees
pairs that stand in some relation, so when a subject is hallucinated far from the reference it
still answers with one of the six, and the placement maps learned from it cover the whole side
of the reference up to the image border. With `none_class`, the pairs the oracle gives no
relation (mostly objects more than `OracleConfig.far_gap` apart) are a seventh class; the
teacher's six relation probabilities then fall off where the relation stops holding. Consumers
that want the six relations (`hallucination`, `paste`) drop the last column of the softmax, so
the six no longer need to sum to one.

Graded outputs (an extension, not in the paper; `RelNetConfig.graded`). Softmax posteriors
answer "which relation", not "how clearly": with or without the none class, the teacher field is
a plateau wherever a relation holds, and so are the maps learned from it, while people (and the
test split's annotators) place where a relation is clearest, near the reference and on its axis.
A graded RelNet has six independent sigmoid outputs trained (binary cross-entropy) to the
oracle's clarity of each relation, `clip(2 * (score - 0.5), 0, 1)` (0 where it does not hold,
rising with alignment and nearness, `scene/relations.py`), on every pair, those in no relation
included (all six targets 0). Its relation posteriors are the sigmoids; its class is the argmax.

The forward pass is split where hallucination cuts in:

    features(x)   stem + layer1 + layer2  -> (B, 128, H/8, W/8)   the paper's conv3_x, stride 8
    head(m)       layer3 + layer4 + global average pool + fc -> (B, 6) logits

so `head(features(x)) == forward(x)`. Layer names follow torchvision's `resnet18` exactly, so a
torchvision state dict loads with `load_torchvision_init` (conv1 extended to the mask channels,
fc left at its random initialisation because the 1000-way ImageNet head does not apply).

Backbones (`RelNetConfig.backbone`, `variants.BACKBONES`): `resnet18` is the network above from
random weights; `resnet18_lite0` (`DualRelNet`) adds an ImageNet EfficientNet-Lite0 stream over
the RGB, concatenated into the stride-8 map; `efficientnet_lite0` (`LiteRelNet`) is Lite0 alone,
the masks through a stem of their own. `build_relnet` makes the one a config names.

Variants (the paper's Table I), see `VARIANTS`:
    full          image + Gaussian attention masks (the paper's model)
    image_binary  image + binary box masks
    masks_only    Gaussian masks only. Choice: the network keeps its 5-channel input (so every
                  variant has the same topology and the same --init path) and the RGB channels
                  are zeroed by the input encoder (`RelNetConfig.uses_image`), for training and
                  evaluation alike. The "masks only" model of the paper is described as "trained
                  only on binary masks"; we keep Gaussian masks for it so that it differs from the
                  full model only in the image; `mask_kind` makes the other pairing one line.

Input resolution: 128 x 96 by default (feature grid 16 x 12), chosen for this CPU-only project
(~42 training img/s on 2 threads vs ~30 at 160 x 120); `RelNetConfig.width/height` change it and
are stored in every checkpoint, so evaluation and hallucination always use the trained size.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from assistant.models.efficientnet_lite import (LITE_SPLIT_BLOCK, LITE_SPLIT_CHANNELS, STEM_CHANNELS,
                                                EfficientNetLite0, ImageNetStride8Stream, SameConv2d,
                                                imagenet_state_dict)
from assistant.models.variants import BACKBONES, VARIANTS, VariantSpec  # noqa: F401  (re-exported)
from assistant.relation import Relation

CHANNELS = ("red", "green", "blue", "reference_mask", "subject_mask")
NUM_CLASSES = len(Relation)
"""The six relations; a none-class RelNet has one output more (index `NONE_CLASS`)."""
NONE_CLASS = len(Relation)
FEATURE_STRIDE = 8
FEATURE_CHANNELS = 128
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class RelNetConfig:
    """Everything needed to rebuild a RelNet and its input encoding; stored in checkpoints."""

    variant: str = "full"
    width: int = 128
    height: int = 96
    base_width: int = 64
    """Channels of the stem/layer1 (64 in ResNet-18; tests use tiny networks with e.g. 8)."""
    none_class: bool = False
    """A seventh output for pairs in no relation (see the module docstring)."""
    graded: bool = False
    """Six sigmoid outputs trained to the oracle's clarity of each relation (see the module docstring)."""
    backbone: str = "resnet18"
    """"resnet18" (random initialisation, the "no ImageNet" ablation), "resnet18_lite0" (`DualRelNet`)
    or "efficientnet_lite0" (`LiteRelNet`); see `variants.BACKBONES`."""

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise ValueError(f"unknown RelNet backbone {self.backbone!r}: known backbones are {', '.join(BACKBONES)}")
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown RelNet variant {self.variant!r}: known variants are {', '.join(VARIANTS)}")
        if self.backbone != "resnet18" and not self.spec.uses_image:
            raise ValueError(f"the {self.variant} variant shows no image, so the ImageNet weights of backbone "
                             f"{self.backbone} would read a blank one: use backbone resnet18")
        if self.width % FEATURE_STRIDE or self.height % FEATURE_STRIDE:
            raise ValueError(f"input size {self.width}x{self.height} must be a multiple of {FEATURE_STRIDE}")
        if self.base_width < 8:
            raise ValueError(f"base width {self.base_width} is too narrow: use 8 or more channels (ResNet-18's is 64)")
        if self.graded and self.none_class:
            raise ValueError("a graded RelNet has no none class: its six outputs are all 0 for pairs in no relation")

    @property
    def spec(self) -> VariantSpec:
        return VARIANTS[self.variant]

    @property
    def feature_size(self) -> tuple[int, int]:
        """(H/8, W/8): the grid on which subject features are implanted."""
        return self.height // FEATURE_STRIDE, self.width // FEATURE_STRIDE

    @property
    def num_classes(self) -> int:
        return NUM_CLASSES + int(self.none_class)

    @property
    def learns_unrelated(self) -> bool:
        """Whether pairs in no relation are training examples (none class or graded)."""
        return self.none_class or self.graded

    @property
    def feature_channels(self) -> int:
        """Channels of the stride-8 map that hallucination implants into."""
        lite = LITE_SPLIT_CHANNELS if self.backbone in ("efficientnet_lite0", "resnet18_lite0") else 0
        return lite + (2 * self.base_width if self.backbone != "efficientnet_lite0" else 0)

    def to_json(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_json(data: dict) -> "RelNetConfig":
        return RelNetConfig(**{k: data[k] for k in ("variant", "width", "height", "base_width", "none_class", "graded", "backbone")
                               if k in data})


def _conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    """torchvision's ResNet BasicBlock (two 3x3 convs, identity or 1x1 projection shortcut)."""

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = _conv3x3(cin, cout, stride)
        self.bn1 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = _conv3x3(cout, cout)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride=stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


def _layer(cin: int, cout: int, blocks: int, stride: int) -> nn.Sequential:
    return nn.Sequential(BasicBlock(cin, cout, stride), *[BasicBlock(cout, cout) for _ in range(blocks - 1)])


class RelNet(nn.Module):
    """ResNet-18 (BasicBlock, [2, 2, 2, 2]) over 5 channels with a 6-way (or 7-way) head, split at layer2."""

    def __init__(self, config: RelNetConfig | None = None) -> None:
        super().__init__()
        self.config = config or RelNetConfig()
        w = self.config.base_width
        self.conv1 = nn.Conv2d(len(CHANNELS), w, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(w)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self.layer1 = _layer(w, w, 2, 1)
        self.layer2 = _layer(w, 2 * w, 2, 2)
        self.layer3 = _layer(2 * w, 4 * w, 2, 2)
        self.layer4 = _layer(4 * w, 8 * w, 2, 2)
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Linear(8 * w, self.config.num_classes)
        for m in self.modules():  # torchvision's initialisation
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Stem + layer1 + layer2: (B, 5, H, W) -> M_o of shape (B, 2*base_width, H/8, W/8)."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer2(self.layer1(x))

    def head(self, features: torch.Tensor) -> torch.Tensor:
        """layer3 + layer4 + pool + fc: feature maps (possibly hallucinated) -> (B, num_classes) logits."""
        x = self.layer4(self.layer3(features))
        return self.fc(torch.flatten(self.avgpool(x), 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))

    def relation_posteriors(self, logits: torch.Tensor) -> torch.Tensor:
        """(B, 6): softmax probabilities of the six relations (without the none class, if any),
        or, for a graded RelNet, each relation's sigmoid clarity."""
        if self.config.graded:
            return torch.sigmoid(logits)
        return torch.softmax(logits, dim=1)[:, :NUM_CLASSES]


def load_torchvision_init(model: nn.Module, state: dict[str, torch.Tensor]) -> list[str]:
    """Copy a torchvision-format resnet18 state dict, or a RelNet's, into `model` (`--init`).

    conv1 (64, 3, 7, 7) is extended to the two mask channels with the mean of its RGB filters
    (so a mask starts out seen like a grey image). The classifier (`fc`, also `resnet.fc` of a
    `DualRelNet`) is skipped: ImageNet's 1000 classes do not apply, and a RelNet's head may
    have another number of outputs. Returns the names that were not loaded. Raises ValueError
    on a shape mismatch, or when no tensor of the file belongs to `model` (another backbone's
    checkpoint would otherwise leave every weight at its initialisation without a word).
    """
    own = model.state_dict()
    skipped = []
    loaded = 0
    for name, value in state.items():
        if name.split(".")[-2:-1] == ["fc"] or name not in own:
            skipped.append(name)
            continue
        if name == "conv1.weight" and value.shape[1] == 3 and own[name].shape[1] == len(CHANNELS):
            extra = value.mean(dim=1, keepdim=True).expand(-1, len(CHANNELS) - 3, -1, -1)
            value = torch.cat([value, extra], dim=1)
        if own[name].shape != value.shape:
            raise ValueError(f"{name}: expected shape {tuple(own[name].shape)}, the file has {tuple(value.shape)}")
        own[name] = value.to(own[name].dtype)
        loaded += 1
    if not loaded:
        raise ValueError("none of its tensors belongs to this network (a checkpoint of another --backbone?)")
    model.load_state_dict(own)
    return skipped


class LiteRelNet(nn.Module):
    """RelNet over an ImageNet EfficientNet-Lite0, split at stride 8 like the ResNet's conv3_x.

    Masks. The RGB goes through Lite0's pretrained stem filters; the two attention masks get a
    stem convolution of their own (`mask_stem`, same shape and stride), *zero-initialised* and
    summed with the RGB stem's output before its batch norm. At step 0 the network therefore is
    Lite0 on the image, exactly as ImageNet trained it, and the mask pathway grows from there.
    Initialising the mask filters as the mean RGB filter instead (as `load_torchvision_init` does
    for the ResNet) would make every mask look like a grey image to filters tuned for photos.
    Even from this start the masks are slow to get through the pretrained filters, which is why
    `DualRelNet` gives them a stream of their own (runs in docs/relnet_experiments.md).

    Split. `features` = stem + blocks[0:5] (stages 1-3): 40 channels at stride 8, where Lite0's
    stage 3 ends, the same stride as the paper's conv3_x. `head` = blocks[5:] + head conv (1280)
    + global average pool + dropout + a new fc (the 1000 ImageNet classes do not apply).
    `head(features(x)) == forward(x)`, so hallucination, implanting and the teacher caches work
    unchanged. Parameters are grouped by `parameter_groups` so a trainer can give the pretrained
    ones a smaller learning rate than the new ones.
    """

    def __init__(self, config: RelNetConfig) -> None:
        super().__init__()
        self.config = config
        self.backbone = EfficientNetLite0()
        self.mask_stem = SameConv2d(len(CHANNELS) - 3, STEM_CHANNELS, 3, 2)
        nn.init.zeros_(self.mask_stem.weight)
        self.fc = nn.Linear(self.backbone._fc.in_features, config.num_classes)
        del self.backbone._fc  # the ImageNet classifier is not part of RelNet

    def load_imagenet(self) -> None:
        """Copy the ImageNet weights into the backbone (strict: every key but the classifier)."""
        state = {k: v for k, v in imagenet_state_dict().items() if not k.startswith("_fc.")}
        self.backbone.load_state_dict(state, strict=True)

    def parameter_groups(self) -> tuple[list[nn.Parameter], list[nn.Parameter]]:
        """(pretrained, new): the backbone's parameters, and the mask stem's and fc's."""
        return list(self.backbone.parameters()), [*self.mask_stem.parameters(), *self.fc.parameters()]

    def features(self, x: torch.Tensor) -> torch.Tensor:
        b = self.backbone
        stem = torch.nn.functional.relu6(b._bn0(b._conv_stem(x[:, :3]) + self.mask_stem(x[:, 3:])))
        return b.run_blocks(stem, 0, LITE_SPLIT_BLOCK)

    def head(self, features: torch.Tensor) -> torch.Tensor:
        b = self.backbone
        x = b.run_blocks(features, LITE_SPLIT_BLOCK)
        x = torch.nn.functional.relu6(b._bn1(b._conv_head(x)))
        return self.fc(b._dropout(torch.flatten(torch.nn.functional.adaptive_avg_pool2d(x, 1), 1)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))

    relation_posteriors = RelNet.relation_posteriors


class DualRelNet(ImageNetStride8Stream, nn.Module):
    """The ResNet-18 RelNet with an ImageNet stream beside it, fused at the implant map (stride 8).

    Two streams, concatenated where hallucination cuts in:
    - the ResNet-18 stem + layer1 + layer2 over all five channels (random initialisation), which
      learns the geometry of the two attention masks, as the plain RelNet does;
    - EfficientNet-Lite0's stem + stages 1-3 over the RGB only, from ImageNet: 40 channels at
      stride 8 that say what the pixels look like (edges, rims, flat tops, textures) in features
      learned from photos rather than from twenty rendered object types.
    `features` returns both, (128 + 40) channels at stride 8, so an implanted subject slice
    carries its ImageNet features along with its ResNet ones. `head` is the ResNet's layer3
    (its first block's 1x1 projection takes the 168 channels) + layer4 + pool + fc, from scratch.
    The masks do not enter the ImageNet stream: through pretrained filters they are slow to get
    through (`LiteRelNet`), while the ResNet stream reads them from its first layer.
    """

    def __init__(self, config: RelNetConfig) -> None:
        super().__init__()
        self.config = config
        self.resnet = RelNet(config)
        w = config.base_width
        self.resnet.layer3 = _layer(2 * w + LITE_SPLIT_CHANNELS, 4 * w, 2, 2)
        for m in self.resnet.layer3.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        self.build_imagenet_stream()

    def parameter_groups(self) -> tuple[list[nn.Parameter], list[nn.Parameter]]:
        """(pretrained, new): the ImageNet stream, and the ResNet stream with the head."""
        return self.imagenet_parameters(), list(self.resnet.parameters())

    def features(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.resnet.features(x), self.imagenet_features(x[:, :3])], dim=1)

    def features_with_image_stream(self, x: torch.Tensor, image_stream: torch.Tensor) -> torch.Tensor:
        """`features(x)` for inputs that all share one RGB image, whose `imagenet_features` (1, 40, h, w)
        are given: only the masks differ between them, and the ImageNet stream never reads the masks.
        Hallucination moves the subject mask over hundreds of cells of one image, so this skips all
        but one pass of the ImageNet stream."""
        return torch.cat([self.resnet.features(x), image_stream.expand(x.shape[0], -1, -1, -1)], dim=1)

    def head(self, features: torch.Tensor) -> torch.Tensor:
        return self.resnet.head(features)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))

    relation_posteriors = RelNet.relation_posteriors


PRETRAINED_RELNETS = (LiteRelNet, DualRelNet)
"""RelNets with an ImageNet part (`load_imagenet`, `parameter_groups`)."""


def build_relnet(config: RelNetConfig | None = None) -> RelNet | LiteRelNet | DualRelNet:
    """The RelNet of `config.backbone`, randomly initialised (checkpoints and inits load on top)."""
    config = config or RelNetConfig()
    builders = {"resnet18": RelNet, "efficientnet_lite0": LiteRelNet, "resnet18_lite0": DualRelNet}
    return builders[config.backbone](config)
