"""Spatial-RelNet: a Fast-SCNN-style encoder-decoder from RGB + reference mask to six placement maps.

The paper (Mees et al., ICRA 2020, Sec. III-C / IV): "an encoding-decoding architecture ...
inspired by the FastSCNN semantic segmentation architecture and initialized randomly. We apply a
per-pixel sigmoid activation function for the last layer instead of softmax." Input: a
(B, 4, H, W) tensor = ImageNet-normalised RGB + the reference attention mask (`CHANNELS`); output
Gamma, (B, 6, H, W) in [0, 1], one map per relation in `Relation` order (inside, left, right,
in_front, behind, on_top). The maps are independent sigmoids, not a softmax over relations: a
pixel may be both "left of" and "in front of" the reference.

Layers (Fast-SCNN, Poudel et al. 2019, Table 1; default widths, 128 x 96 input -> map sizes):

    learning to downsample                                     96x128 -> 12x16 (stride 8)
        conv 3x3 s2, 4 -> 32, BN, ReLU                                   48x64
        DSConv s2 32 -> 48  (depthwise 3x3 + BN + ReLU, pointwise 1x1 + BN + ReLU)   24x32
        DSConv s2 48 -> 64                                               12x16  = the "skip"
    global feature extractor                                   12x16 -> 3x4 (stride 32)
        3 x bottleneck 64 -> 64,   expansion 6, first stride 2           6x8
        3 x bottleneck 64 -> 96,   expansion 6, first stride 2           3x4
        3 x bottleneck 96 -> 128,  expansion 6, stride 1                 3x4
        (bottleneck = MobileNet-v2 inverted residual: 1x1 expand + BN + ReLU, depthwise 3x3
         + BN + ReLU, 1x1 project + BN, identity shortcut when stride 1 and widths match)
        pyramid pooling 128 -> 128 (see below)
    feature fusion                                             -> 12x16, 128 channels
        global branch: bilinear upsample to the skip's size, depthwise 3x3 dilation 4 + BN +
                       ReLU, 1x1 -> 128 + BN
        skip branch:   1x1 64 -> 128 + BN
        add, ReLU
    classifier
        2 x DSConv s1 128 -> 128, dropout 0.1, 1x1 128 -> 6 (with bias)   12x16
    bilinear upsample to H x W, sigmoid (in `forward`; `logits` stops before the sigmoid)

Parameters: about 1.13 M at the default widths (Fast-SCNN has 1.11 M with 19 classes); the tests
pin the range. Choices, where Fast-SCNN or the paper leave room:

- Widths 32/48/64 in learning-to-downsample, 64/96/128 in the bottlenecks, 128 fused, as in
  Fast-SCNN's Table 1. `width_multiplier` scales every width (tests build tiny nets with 1/8);
  the explicit tuples replace them wholesale.
- Pyramid pooling: at 128 x 96 the stride-32 map is only 4 x 3, so Fast-SCNN's bins
  (1, 2, 3, 6) would pool a 3-row map into 6 rows (repeating pixels, no context). We use bins
  (1, 2, 3) with adaptive average pooling, and each bin's output size is clamped per dimension
  to the map (min(bin, h), min(bin, w)) instead of skipping it, so the number of concatenated
  channels, hence the weights, do not depend on the input size. Each bin: 1x1 conv to C/4
  channels (PSPNet's width) + ReLU, bilinear upsample, concatenate with the input (C + 3 C/4),
  1x1 conv + BN + ReLU back to C. The bin branches have a conv bias instead of BatchNorm: the
  1x1 global bin is one value per channel per image, so BN on it fails at batch size 1 and is
  noise at small batches (Spatial-RelNet trains on few images per step on CPU).
- The fusion depthwise conv uses dilation 4 as in Fast-SCNN (`fusion_dilation`), which on the
  upsampled map spans the receptive field of one stride-32 cell's neighbours.
- Input size 128 x 96 by default, the same as RelNet (so one resize serves both and the teacher
  RelNet and the student see the same pixels during training). Sizes must be multiples of 8 (the
  stride-8 skip map is then exact and RelNet's input helpers apply); other strides round up.
  The maps are upsampled to camera resolution in `predict_maps`.
- Initialisation: Kaiming-normal convs, BN weight 1 / bias 0 (as RelNet); the last layer's bias
  is 0, so an untrained net predicts ~0.5 everywhere (no relation preferred).

ImageNet stream (`backbone="fast_scnn_lite0"`, an extension): EfficientNet-Lite0's stem and
stages 1-3 over the RGB, from the ImageNet weights of the registry package, beside learning to
downsample: their 40 stride-8 channels are concatenated to the skip, which feeds both the global
feature extractor and the fusion, as RelNet's `DualRelNet` does at its implant map. The reference
mask does not enter the ImageNet stream. `widen_state_dict` carries a plain Fast-SCNN network
over: the two 1x1 convolutions that read the skip get zero weights on the ImageNet channels, so
the widened network starts out computing exactly the maps of the one it came from, and the
ImageNet features come in as far as training finds them useful.

`assistant.models.spatial_bench.bench_spatial` measures the latency of each stage (`assistant bench spatial`;
recorded in docs/spatial_experiments.md).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from assistant.models.efficientnet_lite import LITE_SPLIT_CHANNELS, ImageNetStride8Stream
from assistant.models.relnet import RelNetConfig
from assistant.models.relnet_input import attention_mask, resize_rgb, rgb_channels, scale_box
from assistant.models.variants import SPATIAL_BACKBONES
from assistant.perception.boxes import Box
from assistant.relation import Relation

CHANNELS = ("red", "green", "blue", "reference_mask")
NUM_MAPS = len(Relation)
SKIP_STRIDE = 8
"""Stride of the learning-to-downsample output (the fusion and classifier resolution)."""
BLOCK_STRIDES = (2, 2, 1)
"""First-block strides of the three bottleneck stages (Fast-SCNN): stride 8 -> 16 -> 32 -> 32."""
MIN_SIZE = 32


@dataclass(frozen=True)
class SpatialRelNetConfig:
    """Everything needed to rebuild a Spatial-RelNet and its input encoding; stored in checkpoints.

    Tuple fields accept lists (JSON) and are stored as tuples. Every invalid value raises a
    ValueError that names the field.
    """

    width: int = 128
    """Network input width in pixels (a multiple of 8, at least 32); the same as RelNet's default."""
    height: int = 96
    """Network input height in pixels (a multiple of 8, at least 32)."""
    downsample_channels: tuple[int, int, int] = (32, 48, 64)
    """Widths of learning-to-downsample: conv3x3 s2, DSConv s2, DSConv s2 (Fast-SCNN)."""
    block_channels: tuple[int, int, int] = (64, 96, 128)
    """Widths of the three bottleneck stages (strides 2, 2, 1)."""
    block_repeats: tuple[int, int, int] = (3, 3, 3)
    """Bottleneck blocks per stage (Fast-SCNN: 3, 3, 3)."""
    expansion: int = 6
    """Inverted-residual expansion factor t."""
    fused_channels: int = 128
    """Width of the feature fusion module and the classifier."""
    pyramid_bins: tuple[int, ...] = (1, 2, 3)
    """Adaptive-average-pooling output sizes of the pyramid pooling module, clamped to the map."""
    fusion_dilation: int = 4
    """Dilation of the depthwise conv on the upsampled global branch (Fast-SCNN: 4)."""
    dropout: float = 0.1
    """Dropout before the classifier's last 1x1 conv (as in the Fast-SCNN reference code)."""
    width_multiplier: float = 1.0
    """Scales every channel width above (rounded, at least 1); 0.125 gives a test-sized net."""
    backbone: str = "fast_scnn"
    """One of `SPATIAL_BACKBONES`: "fast_scnn_lite0" adds the ImageNet Lite0 stream to the skip (module
    docstring); its width is Lite0's, not scaled by `width_multiplier`."""

    def __post_init__(self) -> None:
        if self.backbone not in SPATIAL_BACKBONES:
            raise ValueError(f"SpatialRelNetConfig.backbone must be one of {', '.join(SPATIAL_BACKBONES)}, got {self.backbone!r}")
        for name, length in (("downsample_channels", 3), ("block_channels", 3), ("block_repeats", 3),
                             ("pyramid_bins", None)):
            value = getattr(self, name)
            if not isinstance(value, (tuple, list)) or (length is not None and len(value) != length) or not value:
                want = f"{length} positive integers" if length else "a non-empty list of positive integers"
                raise ValueError(f"SpatialRelNetConfig.{name} must be {want}, got {value!r}")
            if not all(_is_int(v) and v >= 1 for v in value):
                raise ValueError(f"SpatialRelNetConfig.{name} must hold positive integers, got {value!r}")
            object.__setattr__(self, name, tuple(int(v) for v in value))
        for name in ("width", "height"):
            value = getattr(self, name)
            if not _is_int(value) or value < MIN_SIZE or value % SKIP_STRIDE:
                raise ValueError(f"SpatialRelNetConfig.{name} must be an integer multiple of {SKIP_STRIDE} "
                                 f"and at least {MIN_SIZE}, got {value!r}")
        for name in ("expansion", "fused_channels", "fusion_dilation"):
            value = getattr(self, name)
            if not _is_int(value) or value < 1:
                raise ValueError(f"SpatialRelNetConfig.{name} must be a positive integer, got {value!r}")
        if not isinstance(self.dropout, (int, float)) or not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"SpatialRelNetConfig.dropout must be in [0, 1), got {self.dropout!r}")
        if not isinstance(self.width_multiplier, (int, float)) or not self.width_multiplier > 0 \
                or not math.isfinite(self.width_multiplier):
            raise ValueError(f"SpatialRelNetConfig.width_multiplier must be a positive number, got {self.width_multiplier!r}")

    def scaled(self, channels: int) -> int:
        """A nominal width times `width_multiplier`, rounded, at least 1."""
        return max(1, int(round(channels * self.width_multiplier)))

    @property
    def downsample_widths(self) -> tuple[int, int, int]:
        return tuple(self.scaled(c) for c in self.downsample_channels)  # type: ignore[return-value]

    @property
    def block_widths(self) -> tuple[int, int, int]:
        return tuple(self.scaled(c) for c in self.block_channels)  # type: ignore[return-value]

    @property
    def fused_width(self) -> int:
        return self.scaled(self.fused_channels)

    @property
    def imagenet_width(self) -> int:
        """Channels the ImageNet stream adds to the skip (0 without one)."""
        return LITE_SPLIT_CHANNELS if self.backbone == "fast_scnn_lite0" else 0

    @property
    def relnet_input_config(self) -> RelNetConfig:
        """The RelNet "full" input encoding at this size: Spatial-RelNet's RGB and mask channels
        are exactly RelNet's (normalisation, Gaussian reference mask), so the teacher and the
        student see the same inputs during training."""
        return RelNetConfig(variant="full", width=self.width, height=self.height)

    def to_json(self) -> dict:
        data = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}

    @staticmethod
    def from_json(data: dict) -> SpatialRelNetConfig:
        known = {f.name for f in fields(SpatialRelNetConfig)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown SpatialRelNetConfig field(s) {', '.join(unknown)}: known fields are "
                             f"{', '.join(sorted(known))}")
        return SpatialRelNetConfig(**data)


def _is_int(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _conv_bn_relu(cin: int, cout: int, kernel: int, stride: int = 1, groups: int = 1, dilation: int = 1,
                  relu: bool = True) -> nn.Sequential:
    padding = dilation * (kernel // 2)
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, kernel, stride=stride, padding=padding, dilation=dilation,
                                         groups=groups, bias=False), nn.BatchNorm2d(cout)]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class DSConv(nn.Sequential):
    """Depthwise-separable conv: depthwise 3x3 (stride s) + BN + ReLU, pointwise 1x1 + BN + ReLU."""

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__(_conv_bn_relu(cin, cin, 3, stride, groups=cin), _conv_bn_relu(cin, cout, 1))


class Bottleneck(nn.Module):
    """MobileNet-v2 inverted residual (Fast-SCNN's bottleneck, ReLU): expand, depthwise, project."""

    def __init__(self, cin: int, cout: int, stride: int, expansion: int, hidden: int | None = None) -> None:
        super().__init__()
        hidden = hidden or cin * expansion
        self.block = nn.Sequential(_conv_bn_relu(cin, hidden, 1), _conv_bn_relu(hidden, hidden, 3, stride, groups=hidden),
                                   _conv_bn_relu(hidden, cout, 1, relu=False))
        self.residual = stride == 1 and cin == cout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.block(x)
        return x + out if self.residual else out


class PyramidPooling(nn.Module):
    """Pyramid pooling with bins clamped to the map size (see the module docstring)."""

    def __init__(self, channels: int, bins: tuple[int, ...]) -> None:
        super().__init__()
        self.bins = bins
        branch = max(1, channels // 4)
        self.branches = nn.ModuleList(nn.Sequential(nn.Conv2d(channels, branch, 1), nn.ReLU(inplace=True)) for _ in bins)
        self.project = _conv_bn_relu(channels + branch * len(bins), channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        pooled = [F.interpolate(conv(F.adaptive_avg_pool2d(x, (min(b, h), min(b, w)))), size=(h, w), mode="bilinear",
                                align_corners=False) for b, conv in zip(self.bins, self.branches)]
        return self.project(torch.cat([x, *pooled], dim=1))


class FeatureFusion(nn.Module):
    """Fast-SCNN's FFM: upsample + dilated depthwise + 1x1 on the global branch, 1x1 on the skip, add, ReLU."""

    def __init__(self, skip_channels: int, global_channels: int, out_channels: int, dilation: int) -> None:
        super().__init__()
        self.global_dw = _conv_bn_relu(global_channels, global_channels, 3, groups=global_channels, dilation=dilation)
        self.global_proj = _conv_bn_relu(global_channels, out_channels, 1, relu=False)
        self.skip_proj = _conv_bn_relu(skip_channels, out_channels, 1, relu=False)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, skip: torch.Tensor, global_features: torch.Tensor) -> torch.Tensor:
        up = F.interpolate(global_features, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.relu(self.skip_proj(skip) + self.global_proj(self.global_dw(up)))


class SpatialRelNet(ImageNetStride8Stream, nn.Module):
    """(B, 4, H, W) RGB + reference mask -> (B, 6, H, W) per-relation placement probabilities."""

    def __init__(self, config: SpatialRelNetConfig | None = None) -> None:
        super().__init__()
        self.config = config or SpatialRelNetConfig()
        cfg = self.config
        d1, d2, d3 = cfg.downsample_widths
        fused = cfg.fused_width
        self.downsample = nn.Sequential(_conv_bn_relu(len(CHANNELS), d1, 3, 2), DSConv(d1, d2, 2), DSConv(d2, d3, 2))
        skip = d3 + cfg.imagenet_width
        stages, cin, hidden = [], skip, d3 * cfg.expansion  # the ImageNet channels do not widen the first block
        for cout, repeats, stride in zip(cfg.block_widths, cfg.block_repeats, BLOCK_STRIDES):
            stages.append(nn.Sequential(*[Bottleneck(cin, cout, stride, cfg.expansion, hidden) if i == 0 else
                                          Bottleneck(cout, cout, 1, cfg.expansion) for i in range(repeats)]))
            cin, hidden = cout, None
        self.bottlenecks = nn.Sequential(*stages)
        self.pyramid = PyramidPooling(cin, cfg.pyramid_bins)
        self.fusion = FeatureFusion(skip, cin, fused, cfg.fusion_dilation)
        self.classifier = nn.Sequential(DSConv(fused, fused), DSConv(fused, fused), nn.Dropout(cfg.dropout),
                                        nn.Conv2d(fused, NUM_MAPS, 1))
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        if cfg.imagenet_width:
            self.build_imagenet_stream()

    def load_imagenet(self) -> None:
        if not self.config.imagenet_width:
            raise ValueError(f"a Spatial-RelNet with backbone {self.config.backbone!r} has no ImageNet stream")
        ImageNetStride8Stream.load_imagenet(self)

    def parameter_groups(self) -> tuple[list[nn.Parameter], list[nn.Parameter]]:
        """(pretrained, new): the ImageNet stream's parameters (empty without one), and all others."""
        pretrained = self.imagenet_parameters() if self.config.imagenet_width else []
        ids = {id(p) for p in pretrained}
        return pretrained, [p for p in self.parameters() if id(p) not in ids]

    def skip_features(self, x: torch.Tensor) -> torch.Tensor:
        """The stride-8 map: learning to downsample, with the ImageNet stream's channels after it."""
        skip = self.downsample(x)
        if not self.config.imagenet_width:
            return skip
        return torch.cat([skip, self.imagenet_features(x[:, :3])], dim=1)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 4, H, W) -> (B, 6, H, W) pre-sigmoid scores (upsampled bilinearly from stride 8)."""
        skip = self.skip_features(x)
        global_features = self.pyramid(self.bottlenecks(skip))
        out = self.classifier(self.fusion(skip, global_features))
        return F.interpolate(out, size=x.shape[-2:], mode="bilinear", align_corners=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 4, H, W) -> Gamma, (B, 6, H, W) in [0, 1]: sigmoid(logits(x))."""
        return torch.sigmoid(self.logits(x))


SKIP_READERS = ("bottlenecks.0.0.block.0.0.weight", "fusion.skip_proj.0.weight")
"""The 1x1 convolutions that read the stride-8 skip, whose input grows by the ImageNet channels."""


def widen_state_dict(plain: dict[str, torch.Tensor], model: SpatialRelNet) -> dict[str, torch.Tensor]:
    """A Fast-SCNN network's state dict carried over to `model`, the same network with the ImageNet
    stream: the skip readers keep their weights on the Fast-SCNN channels and get zeros on the
    ImageNet ones (so the maps are unchanged), the ImageNet stream keeps `model`'s own weights."""
    target = model.state_dict()
    if set(plain) != {k for k in target if not k.startswith("imagenet_")}:
        raise ValueError("widen_state_dict: the source is not this network without its ImageNet stream")
    state = dict(target)
    for key, value in plain.items():
        if key in SKIP_READERS:
            widened = torch.zeros_like(target[key])
            widened[:, :value.shape[1]] = value
            value = widened
        if value.shape != target[key].shape:
            raise ValueError(f"widen_state_dict: {key} has shape {tuple(value.shape)}, this network's "
                             f"{tuple(target[key].shape)}")
        state[key] = value.to(target[key].dtype)
    return state


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def encode_input(rgb_small: np.ndarray, reference: Box, config: SpatialRelNetConfig) -> torch.Tensor:
    """(4, H, W) float32 input from a uint8 (H, W, 3) image already at input size and the reference
    box at input resolution: RelNet's normalised RGB + RelNet's Gaussian reference mask."""
    if rgb_small.shape != (config.height, config.width, 3):
        raise ValueError(f"encode_input expects a ({config.height}, {config.width}, 3) image at the network's input "
                         f"size, got shape {rgb_small.shape}; resize it first (resize_to_input)")
    relnet_config = config.relnet_input_config
    channels = np.concatenate([rgb_channels(rgb_small, relnet_config), attention_mask(reference, relnet_config)[None]])
    return torch.from_numpy(np.ascontiguousarray(channels, dtype=np.float32))


def resize_to_input(rgb_camera: np.ndarray, reference_camera: Box, config: SpatialRelNetConfig) -> tuple[np.ndarray, Box]:
    """Camera image (area interpolation) and reference box (`scale_box`) at the network's input size."""
    camera_height, camera_width = rgb_camera.shape[:2]
    rgb_small = resize_rgb(rgb_camera, config.relnet_input_config)
    box = scale_box(reference_camera, config.width / camera_width, config.height / camera_height, config.width, config.height)
    return rgb_small, box


def upsample_maps(maps: torch.Tensor, width: int, height: int) -> np.ndarray:
    """(6, h, w) probability maps -> float32 (6, height, width), bilinear (half-pixel centres, like
    cv2.INTER_LINEAR). Bilinear weights are convex, so the values stay in [0, 1]."""
    if maps.shape[-2:] != (height, width):
        maps = F.interpolate(maps[None], size=(height, width), mode="bilinear", align_corners=False)[0]
    return np.ascontiguousarray(maps.numpy(), dtype=np.float32)


def predict_maps(model: SpatialRelNet, rgb_camera: np.ndarray, reference_camera: Box) -> np.ndarray:
    """The runtime path: uint8 (Hc, Wc, 3) camera image + reference box at camera resolution ->
    float32 (6, Hc, Wc) placement probabilities in `Relation` channel order.

    Runs in eval mode under `torch.inference_mode` (the model's train/eval mode is restored).
    """
    if rgb_camera.ndim != 3 or rgb_camera.shape[2] != 3 or rgb_camera.dtype != np.uint8:
        raise ValueError(f"predict_maps expects a uint8 (H, W, 3) camera image, got {rgb_camera.dtype} {rgb_camera.shape}")
    camera_height, camera_width = rgb_camera.shape[:2]
    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode():
            rgb_small, box = resize_to_input(rgb_camera, reference_camera, model.config)
            device = next(model.parameters()).device
            maps = model(encode_input(rgb_small, box, model.config)[None].to(device))[0].cpu()
            return upsample_maps(maps, camera_width, camera_height)
    finally:
        model.train(was_training)
