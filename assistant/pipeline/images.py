"""Images of a trial for people: the camera view with the heatmap and the chosen pixel, before and after."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from assistant.outputs import make_folder, write_image, write_text
from assistant.pipeline.trial import Trial


@dataclass(frozen=True)
class TrialImages:
    before: np.ndarray
    """RGB camera image before the place."""
    heatmap: np.ndarray
    """(H, W) map of the asked relation."""
    allowed: np.ndarray
    """(H, W) boolean placement mask."""
    chosen: tuple[int, int]
    candidates: list[tuple[int, int]]
    after: np.ndarray


def heatmap_overlay(rgb: np.ndarray, heatmap: np.ndarray, alpha: float = 0.55, peak: float | None = None) -> np.ndarray:
    """The heatmap in the JET colour map blended over the image where it is non-zero (RGB in, RGB out).

    Colours span [0, peak]; by default peak is the map's maximum (pass 1.0 to show probabilities as they are).
    """
    peak = float(heatmap.max()) if peak is None else float(peak)
    if peak <= 0:
        return rgb.copy()
    colours = cv2.applyColorMap(np.uint8(np.clip(heatmap / peak, 0, 1) * 255), cv2.COLORMAP_JET)[..., ::-1]
    weight = (alpha * np.clip(heatmap / peak * 3.0, 0, 1))[..., None]
    return (rgb * (1 - weight) + colours * weight).astype(np.uint8)


CAPTION_FONT = cv2.FONT_HERSHEY_SIMPLEX
CAPTION_SCALE = 0.6


def draw_caption(image: np.ndarray, text: str, origin: tuple[int, int] = (8, 22)) -> np.ndarray:
    """Write `text` in white with a one-pixel black outline at `origin` (the baseline's left end), in place.

    The outline is the same thin text drawn at the eight one-pixel offsets: OpenCV advances each glyph by
    more at a larger thickness, so a thick black copy under a thin white one drifts apart letter by letter
    and the caption reads as two overlapping texts.
    """
    u, v = origin
    for du in (-1, 0, 1):
        for dv in (-1, 0, 1):
            if du or dv:
                cv2.putText(image, text, (u + du, v + dv), CAPTION_FONT, CAPTION_SCALE, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, text, (u, v), CAPTION_FONT, CAPTION_SCALE, (255, 255, 255), 1, cv2.LINE_AA)
    return image


def write_trial_images(out: Path, images: TrialImages, trial: Trial, scale: int = 2) -> None:
    """Write before.png, heatmap.png (overlay, candidates, chosen pixel), after.png and trial.json into `out`."""
    out = make_folder(Path(out), "--out")

    def big(image: np.ndarray) -> np.ndarray:
        return cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)

    overlay = big(heatmap_overlay(images.before, images.heatmap))
    dimmed = big((~images.allowed).astype(np.uint8))[..., None].astype(bool)
    overlay = np.where(dimmed, (overlay * 0.75).astype(np.uint8), overlay)
    for u, v in images.candidates:
        cv2.circle(overlay, (u * scale, v * scale), 3, (255, 255, 255), 1, cv2.LINE_AA)
    u, v = images.chosen
    cv2.drawMarker(overlay, (u * scale, v * scale), (255, 0, 255), cv2.MARKER_CROSS, 18, 2, cv2.LINE_AA)
    draw_caption(overlay, f"{trial.instruction.relation.value} {trial.instruction.reference} ({trial.heatmaps})")
    for name, image in (("before.png", big(images.before)), ("heatmap.png", overlay), ("after.png", big(images.after))):
        write_image(out / name, image)
    write_text(out / "trial.json", json.dumps(trial.to_json(), indent=1) + "\n", "--out")
