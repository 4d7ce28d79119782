"""The paper's "paste" baseline: paste the subject's pixels elsewhere in the RGB image and classify.

Instead of implanting the subject's layer2 features (`assistant.models.hallucination`), this
teacher cuts the subject's visible pixels out of the RGB image, pastes them at the sampled
location, and lets the same frozen, image-level RelNet classify the pasted image. The paper
(Sec. IV-B) reports that this baseline trains a worse Spatial-RelNet (IoU 0.44 / 0.40 / 0.30 at
thresholds 0.25 / 0.5 / 0.75, against 0.63 / 0.60 / 0.44 with hallucination): the pasting artifacts
(hard, aliased edges; a second copy of the subject; lighting and shadows that do not fit the new
place) give features RelNet never saw in training, and Spatial-RelNet learns from those.

What is pasted. The subject's *visible* pixels (its segmentation label, so whatever occludes it is
not part of the cut-out) at the network's input resolution: the RGB is the input-resolution image
(`resize_rgb`, area interpolation, so the cut-out's edge pixels are already blended with what was
behind the subject, one of the artifacts); the pixel mask is the dataset segmentation resized
with pixel-centre nearest neighbour (`cv2.INTER_NEAREST_EXACT`, aligned with the area-resized RGB;
a binary mask must stay binary), intersected with the subject's input-resolution box. Should
nearest neighbour drop every pixel of a tiny or thin object (the dataset keeps objects from 30
visible pixels at 320 x 240, about 5 at 128 x 96), every input pixel that any subject pixel covers
is taken instead, so a subject never vanishes.

Where. (u, v) are cells of the stride-8 grid, as for implanting: the cut-out is translated so its
box is `moved_box(subject_box, (u, v))`, i.e. its centre lands on the cell centre
((u + 0.5) * 8 - 0.5, (v + 0.5) * 8 - 0.5). Translation only (no scaling for depth, no blending);
pixels that land outside the image are dropped (clipped at the borders, no wrap-around). The
pasted pixels cover whatever is there, the reference included.

What stays. The original subject stays where it is (pasting never erases, mirroring implanting,
which adds features and never removes the real subject's): at the subject's own cell, when its box
centre is that cell's centre, the pasted image equals the original one. The reference mask stays.

Subject mask. Moves with the pasted pixels: the subject attention mask is that of the moved box,
as in the implant teacher's FOLLOW mode (`MaskMode.FOLLOW`), so image and mask agree on where the
subject is, as in every scene RelNet was trained on. For variants without the image
(masks only), pasting changes nothing and only the mask moves.

Cost. One full RelNet forward pass per location, batched in chunks of `batch` (the FOLLOW implant
teacher also runs the stem per location, so the two cost about the same).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from assistant.models.hallucination import IMPLANT_BATCH, grid_cells, moved_box
from assistant.models.relnet import RelNet, RelNetConfig
from assistant.models.relnet_input import attention_mask, encode, rgb_channels
from assistant.perception.boxes import Box


def subject_pixels(segmentation: np.ndarray, label: int, box: Box, config: RelNetConfig) -> np.ndarray:
    """(H, W) bool mask at input resolution of segmentation label `label` (k = objects[k - 1]).

    `segmentation` is the dataset's uint8 label image at its own resolution, `box` the subject's
    box at input resolution; see the module docstring for the resizing.
    """
    size = (config.width, config.height)
    own = (segmentation == label).astype(np.uint8)
    mask = cv2.resize(own, size, interpolation=cv2.INTER_NEAREST_EXACT) > 0
    if not mask.any():
        mask = cv2.resize(own.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0
    inside = np.zeros_like(mask)
    inside[max(box.v0, 0):box.v1, max(box.u0, 0):box.u1] = True
    return mask & inside


def paste_shifts(box: Box, cells: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """(N, 2) integer translations (du, dv) that move `box` onto each cell (u, v) of `cells` (N, 2)."""
    out = []
    for u, v in cells.tolist():
        moved = moved_box(box, (u, v), width, height)
        out.append((moved.u0 - box.u0, moved.v0 - box.v0))
    return torch.tensor(out, dtype=torch.long).reshape(-1, 2)


def paste(canvas: torch.Tensor, values: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor,
          shifts: torch.Tensor) -> torch.Tensor:
    """Batched translate-and-paste, in place: canvas[n, rows + dv_n, cols + du_n] = values.

    canvas: (N, H, W, C) channels-last images, one per shift (modified and returned)
    values: (K, C) the cut-out's pixel values; rows, cols: (K,) their coordinates
    shifts: (N, 2) translations (du, dv)
    Targets outside the image are dropped. A translation is injective, so no two source pixels
    write the same target. Vectorised: one index_put over all N x K targets.
    """
    n, h, w = canvas.shape[:3]
    tv = rows[None, :] + shifts[:, 1:2]  # (N, K)
    tu = cols[None, :] + shifts[:, 0:1]
    ok = (tv >= 0) & (tv < h) & (tu >= 0) & (tu < w)
    batch = torch.arange(n)[:, None].expand_as(tv)
    source = torch.arange(rows.shape[0])[None, :].expand_as(tv)
    canvas[batch[ok], tv[ok], tu[ok]] = values[source[ok]]
    return canvas


class Paster:
    """Posteriors of a frozen RelNet for one scene with the subject's pixels pasted at grid cells.

    Same interface as `Hallucinator` (`posteriors(cells)`, `field()`, `feature_hw`), so the teacher
    cache and training take either. `rgb` is the uint8 (H, W, 3) image at input resolution,
    `pixels` the subject's (H, W) bool mask at input resolution (`subject_pixels`), boxes at input
    resolution. See the module docstring for what is pasted and what stays.
    """

    def __init__(self, model: RelNet, rgb: np.ndarray, pixels: np.ndarray, subject_box: Box, reference_box: Box,
                 batch: int = IMPLANT_BATCH) -> None:
        self.model = model.eval()
        self.config = model.config
        cfg = self.config
        if rgb.shape != (cfg.height, cfg.width, 3) or pixels.shape != (cfg.height, cfg.width):
            raise ValueError(f"rgb {rgb.shape} and pixels {pixels.shape} must be at the input size "
                             f"{cfg.height}x{cfg.width}")
        self.rgb = rgb
        self.subject_box = subject_box
        self.reference_box = reference_box
        self.batch = batch
        self.base = encode(rgb, reference_box, subject_box, cfg).permute(1, 2, 0).contiguous()  # (H, W, 5)
        rows, cols = np.nonzero(pixels)
        self.rows = torch.from_numpy(rows.astype(np.int64))
        self.cols = torch.from_numpy(cols.astype(np.int64))
        normalised = torch.from_numpy(rgb_channels(rgb, cfg)).permute(1, 2, 0)  # (H, W, 3)
        self.values = normalised[self.rows, self.cols]  # (K, 3)

    @property
    def feature_hw(self) -> tuple[int, int]:
        return self.config.feature_size

    def _shifts(self, cells: torch.Tensor) -> torch.Tensor:
        return paste_shifts(self.subject_box, cells, self.config.width, self.config.height)

    def images(self, cells: torch.Tensor) -> np.ndarray:
        """(N, H, W, 3) uint8: the pasted RGB images at `cells` (for tests and figures)."""
        cells = torch.as_tensor(cells, dtype=torch.long).reshape(-1, 2)
        rgb = torch.from_numpy(np.ascontiguousarray(self.rgb))
        canvas = rgb[None].repeat(cells.shape[0], 1, 1, 1)
        return paste(canvas, rgb[self.rows, self.cols], self.rows, self.cols, self._shifts(cells)).numpy()

    def inputs(self, cells: torch.Tensor) -> torch.Tensor:
        """(N, 5, H, W) RelNet inputs: pasted RGB, reference mask, subject mask of the moved box."""
        cfg = self.config
        cells = torch.as_tensor(cells, dtype=torch.long).reshape(-1, 2)
        canvas = self.base[None].repeat(cells.shape[0], 1, 1, 1)  # (N, H, W, 5)
        shifts = self._shifts(cells)
        if cfg.spec.uses_image:
            paste(canvas[..., :3], self.values, self.rows, self.cols, shifts)
        masks = [attention_mask(moved_box(self.subject_box, (u, v), cfg.width, cfg.height), cfg)
                 for u, v in cells.tolist()]
        if masks:
            canvas[..., 4] = torch.from_numpy(np.stack(masks))
        return canvas.permute(0, 3, 1, 2).contiguous()

    def posteriors(self, cells: torch.Tensor) -> torch.Tensor:
        """(N, 6) relation posteriors with the subject pasted at each (u, v) of `cells` (N, 2).

        `RelNet.relation_posteriors`: the softmax without a none-class RelNet's "no relation"
        column, or a graded RelNet's six sigmoid clarities.
        """
        cells = torch.as_tensor(cells, dtype=torch.long).reshape(-1, 2)
        out = []
        with torch.inference_mode():
            for start in range(0, cells.shape[0], self.batch):
                out.append(self.model.relation_posteriors(self.model(self.inputs(cells[start:start + self.batch]))))
        return torch.cat(out) if out else torch.zeros(0, 6)

    def field(self) -> torch.Tensor:
        """(6, Hf, Wf): the posterior for the subject pasted at every grid cell."""
        hf, wf = self.feature_hw
        return self.posteriors(grid_cells((hf, wf))).T.reshape(6, hf, wf).contiguous()
