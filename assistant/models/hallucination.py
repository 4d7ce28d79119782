"""Hallucinating scenes: implant a subject's RelNet features elsewhere and classify the result.

The paper: run RelNet up to conv3_x (here `RelNet.features`, the output of layer2: 128 channels,
stride 8) to get the scene feature map M_o; cut the feature slice s of the subject item from its
box; implant by summation, phi(M_o, s, u, v) = M_o + M_s(u, v), where M_s is zero except for s
pasted at (u, v); continue the forward pass (`RelNet.head`); the softmax posterior says which
relation the two items would form if the subject stood there.

Choices where the paper is silent or does not fit our resolution (all documented, switchable):

Slice. `cut_slice` takes the feature cells the subject's box covers at feature resolution:
rows floor(v0/8) .. ceil(v1/8) and columns floor(u0/8) .. ceil(u1/8) of the input-resolution box,
at least one cell each way. The paper's fixed 128 x 10 x 10 slice belongs to its larger input
(a 10 x 10 slice would cover most of our 16 x 12 grid), so by default the slice keeps the box's own
size at feature resolution; `slice_size=(h, w)` resamples it bilinearly to a fixed size instead
(`slice_size=(10, 10)` is the paper's setting).

Position. (u, v) are cells of the stride-8 grid (column, row). The slice is pasted *centred* on
the cell: its top-left cell is (u - w // 2, v - h // 2); whatever falls outside the map is
clipped. The matching input pixel is the cell centre ((u + 0.5) * 8 - 0.5, (v + 0.5) * 8 - 0.5).

Subject mask. RelNet's input has a subject attention mask, and in training it always marked the
subject's true box, so it is a strong cue (the masks-only model reaches most of the accuracy).
`MaskMode` says what it shows while hallucinating:
- FOLLOW (default): the subject mask is recomputed for the subject's box moved so its centre is
  the implant cell's centre, and M_o is computed from that input (image + reference mask + moved
  subject mask); the slice s is always cut from the features of the real scene (subject mask at
  the real box). Mask and implanted features agree on where the subject is, as in every scene
  RelNet was trained on. Costs one `features` pass per location (batched); of a two-stream
  RelNet (`DualRelNet`) only the mask-reading ResNet stream's, as its ImageNet stream sees the RGB
  alone, which is the same at every location.
- FIXED: M_o is computed once with the subject mask at its real box; only the features move.
  Cheap (one `features` pass per pair), but the mask keeps telling RelNet where the subject
  really is, which tends to make the posterior field flat.
- NONE: the subject mask channel is zero when computing M_o (RelNet never saw that in training).
The subject's own pixels stay where they are in the image in every mode (we implant, never erase).

Operation. `ImplantOp.ADD` (default) is the paper's summation M_o + M_s. Two ablations beyond the
paper change what happens where the slice lands on something (the reference, for "in front" from
an oblique camera, "on top" and "inside"), since a sum there is up to twice as strong as any cell
RelNet was trained on:
- `REPLACE`: the covered cells take the slice's values, phi = M_o * (1 - C) + M_s with C the
  slice's footprint, as pasted pixels hide what was under them (the reference's too);
- `MAX`: the elementwise maximum, phi = max(M_o, M_s) on the footprint: both objects' features
  stay, each at its own strength (layer2's output follows a ReLU, so both are >= 0).
"""

from __future__ import annotations

import math
from enum import Enum

import numpy as np
import torch
import torch.nn.functional as F

from assistant.models.relnet import FEATURE_STRIDE, RelNet
from assistant.models.relnet_input import attention_mask
from assistant.perception.boxes import Box


IMPLANT_BATCH = 16
"""Hallucinated scenes per pass. The batch never changes a posterior, only the speed: on CPU, at a
256 x 192 input, batches of 8-32 scenes run faster than large ones, whose activations outgrow the
processor's caches (`docs/relnet.md`)."""


class MaskMode(str, Enum):
    FOLLOW = "follow"
    FIXED = "fixed"
    NONE = "none"


class ImplantOp(str, Enum):
    """How the subject's slice enters the scene's feature map (see the module docstring)."""

    ADD = "add"
    REPLACE = "replace"
    MAX = "max"


def feature_cells(box: Box, feature_hw: tuple[int, int]) -> tuple[int, int, int, int]:
    """(row0, row1, col0, col1) of the stride-8 cells an input-resolution box covers."""
    hf, wf = feature_hw
    r0 = min(box.v0 // FEATURE_STRIDE, hf - 1)
    c0 = min(box.u0 // FEATURE_STRIDE, wf - 1)
    r1 = max(min(-(-box.v1 // FEATURE_STRIDE), hf), r0 + 1)
    c1 = max(min(-(-box.u1 // FEATURE_STRIDE), wf), c0 + 1)
    return r0, r1, c0, c1


def cut_slice(features: torch.Tensor, box: Box, slice_size: tuple[int, int] | None = None) -> torch.Tensor:
    """The subject's slice (C, h, w) of one feature map (C, Hf, Wf); see the module docstring."""
    r0, r1, c0, c1 = feature_cells(box, features.shape[-2:])
    s = features[..., r0:r1, c0:c1]
    if slice_size is not None and tuple(s.shape[-2:]) != tuple(slice_size):
        s = F.interpolate(s[None], size=slice_size, mode="bilinear", align_corners=False)[0]
    return s


def implant(features: torch.Tensor, slices: torch.Tensor, sizes: torch.Tensor, cells: torch.Tensor,
            op: ImplantOp = ImplantOp.ADD) -> torch.Tensor:
    """Batched phi(M_o, s, u, v) = M_o + M_s(u, v), or the REPLACE / MAX ablation (module docstring).

    features: (N, C, Hf, Wf) scene maps M_o (or (C, Hf, Wf), shared by all N implants)
    slices:   (N, C, hmax, wmax) slices, each in the top-left corner of its zero-padded block
              (or (C, h, w), one slice for all)
    sizes:    (N, 2) true (h, w) of each slice (ignored rows/cols beyond it must be zero-padded)
    cells:    (N, 2) implant cells (u, v) = (column, row) on the feature grid
    Returns (N, C, Hf, Wf). Vectorised: M_s is gathered with index arithmetic, no Python loop.
    """
    n = cells.shape[0]
    if features.dim() == 3:
        features = features.expand(n, -1, -1, -1)
    if slices.dim() == 3:
        slices = slices.expand(n, -1, -1, -1)
    _, c, hf, wf = features.shape
    hmax, wmax = slices.shape[-2:]
    sizes = sizes.to(torch.long).reshape(-1, 2).expand(n, 2)
    cells = cells.to(torch.long)
    top = cells[:, 1] - sizes[:, 0] // 2  # (N,)
    left = cells[:, 0] - sizes[:, 1] // 2
    dj = torch.arange(hf)[None, :] - top[:, None]  # (N, Hf): slice row for each map row
    dk = torch.arange(wf)[None, :] - left[:, None]  # (N, Wf)
    dj = torch.where((dj >= 0) & (dj < sizes[:, :1]), dj, hmax)  # out of range -> the zero pad row
    dk = torch.where((dk >= 0) & (dk < sizes[:, 1:]), dk, wmax)
    padded = F.pad(slices, (0, 1, 0, 1))  # (N, C, hmax + 1, wmax + 1), last row/col zero
    batch = torch.arange(n)[:, None, None]
    m_s = padded.permute(0, 2, 3, 1)[batch, dj[:, :, None], dk[:, None, :]]  # (N, Hf, Wf, C)
    m_s = m_s.permute(0, 3, 1, 2)
    if ImplantOp(op) is ImplantOp.ADD:
        return features + m_s
    covered = (dj < hmax)[:, :, None] & (dk < wmax)[:, None, :]  # (N, Hf, Wf): the slice's footprint C
    inside = m_s if ImplantOp(op) is ImplantOp.REPLACE else torch.maximum(features, m_s)
    return torch.where(covered[:, None], inside, features)


def implant_one(features: torch.Tensor, s: torch.Tensor, u: int, v: int, op: ImplantOp = ImplantOp.ADD) -> torch.Tensor:
    """Reference (unbatched, loop-free-of-tricks) implant of one slice at cell (u, v), for tests."""
    out = features.clone()
    h, w = s.shape[-2:]
    top, left = v - h // 2, u - w // 2
    hf, wf = features.shape[-2:]
    for j in range(h):
        for k in range(w):
            if 0 <= top + j < hf and 0 <= left + k < wf:
                if ImplantOp(op) is ImplantOp.ADD:
                    out[..., top + j, left + k] += s[..., j, k]
                elif ImplantOp(op) is ImplantOp.REPLACE:
                    out[..., top + j, left + k] = s[..., j, k]
                else:
                    out[..., top + j, left + k] = torch.maximum(out[..., top + j, left + k], s[..., j, k])
    return out


def grid_cells(feature_hw: tuple[int, int]) -> torch.Tensor:
    """All (u, v) cells of a feature grid, row-major: (Hf * Wf, 2)."""
    hf, wf = feature_hw
    v, u = torch.meshgrid(torch.arange(hf), torch.arange(wf), indexing="ij")
    return torch.stack([u.reshape(-1), v.reshape(-1)], dim=1)


def moved_box(box: Box, cell: tuple[int, int], width: int, height: int) -> Box:
    """The input-resolution box of the same size centred on the centre of grid cell (u, v).

    Not clipped: the attention mask of a box partly outside the image is still well defined.
    """
    u, v = cell
    cu = (u + 0.5) * FEATURE_STRIDE - 0.5
    cv = (v + 0.5) * FEATURE_STRIDE - 0.5
    u0 = int(math.floor(cu - (box.width - 1) / 2.0 + 0.5))
    v0 = int(math.floor(cv - (box.height - 1) / 2.0 + 0.5))
    return Box(u0, v0, u0 + box.width, v0 + box.height)


class Hallucinator:
    """Posteriors of a frozen RelNet for one scene with the subject implanted at grid cells.

    `image_input` is the (5, H, W) encoded input of the real scene (subject mask at the real box);
    boxes are at input resolution. Call `posteriors(cells)` for any set of cells (batched in
    chunks of `batch`) or `field()` for every cell: a (6, Hf, Wf) tensor.
    """

    def __init__(self, model: RelNet, image_input: torch.Tensor, subject_box: Box,
                 mask_mode: MaskMode = MaskMode.FOLLOW, slice_size: tuple[int, int] | None = None,
                 batch: int = IMPLANT_BATCH, op: ImplantOp = ImplantOp.ADD) -> None:
        self.model = model.eval()
        self.config = model.config
        self.mode = MaskMode(mask_mode)
        self.op = ImplantOp(op)
        self.subject_box = subject_box
        self.batch = batch
        self.input = image_input
        # A two-stream RelNet's ImageNet stream reads the RGB only, which is the same at every cell
        self.image_stream = None
        with torch.inference_mode():
            if self.mode is MaskMode.FOLLOW and hasattr(model, "features_with_image_stream"):
                self.image_stream = model.imagenet_features(image_input[None, :3])
            real = model.features(image_input[None])[0]
            self.slice = cut_slice(real, subject_box, slice_size)
            if self.mode is MaskMode.FIXED:
                self.scene = real
            elif self.mode is MaskMode.NONE:
                blank = image_input.clone()
                blank[4] = 0.0
                self.scene = model.features(blank[None])[0]
            else:
                self.scene = None

    @property
    def feature_hw(self) -> tuple[int, int]:
        return self.config.feature_size

    def _scene_maps(self, cells: torch.Tensor) -> torch.Tensor:
        if self.scene is not None:
            return self.scene
        cfg = self.config
        inputs = self.input[None].repeat(cells.shape[0], 1, 1, 1)
        for i, (u, v) in enumerate(cells.tolist()):
            box = moved_box(self.subject_box, (u, v), cfg.width, cfg.height)
            inputs[i, 4] = torch.from_numpy(attention_mask(box, cfg))
        if self.image_stream is not None:
            return self.model.features_with_image_stream(inputs, self.image_stream)
        return self.model.features(inputs)

    def posteriors(self, cells: torch.Tensor) -> torch.Tensor:
        """(N, 6) relation posteriors with the subject implanted at each (u, v) of `cells` (N, 2).

        `RelNet.relation_posteriors`: the softmax without a none-class RelNet's "no relation"
        column, or a graded RelNet's six sigmoid clarities.
        """
        cells = torch.as_tensor(cells, dtype=torch.long).reshape(-1, 2)
        h, w = self.slice.shape[-2:]
        out = []
        with torch.inference_mode():
            for start in range(0, cells.shape[0], self.batch):
                chunk = cells[start:start + self.batch]
                maps = implant(self._scene_maps(chunk), self.slice, torch.tensor([h, w]), chunk, self.op)
                out.append(self.model.relation_posteriors(self.model.head(maps)))
        return torch.cat(out) if out else torch.zeros(0, 6)

    def field(self) -> torch.Tensor:
        """(6, Hf, Wf): the posterior for the subject implanted at every grid cell."""
        hf, wf = self.feature_hw
        return self.posteriors(grid_cells((hf, wf))).T.reshape(6, hf, wf).contiguous()


def field_to_image(field: np.ndarray, width: int, height: int) -> np.ndarray:
    """Upsample a (Hf, Wf) field to an image size (bilinear, cell centres at the cell centres)."""
    import cv2

    return cv2.resize(field.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
