"""A structured-light depth sensor (Kinect v1 / Asus Xtion class): what it makes of a perfect depth image.

The renderer's depth is exact. A real RGB-D camera of the kind the paper's PR2 carried is not,
and `StructuredLightNoise.apply` turns the exact depth into what such a sensor reports, in the
order the sensor's physics works:

1. **Lateral noise** (Nguyen et al. 2012, eq. 2): each pixel reports the depth of a neighbour
   shifted by a Gaussian of sigma_L = 0.8 + 0.035 theta / (pi/2 - theta) pixels of the native
   640 x 480 image (theta: angle between the surface normal and the line of sight), scaled to
   this image's focal length and rounded to whole pixels. On flat surfaces it changes little;
   at object borders it makes the silhouette in depth ragged against the RGB's.
2. **Axial noise** (Nguyen et al. 2012, eq. 1): Gaussian, sigma_z = 0.0012 + 0.0019 (z - 0.4)^2
   + 0.0001 / sqrt(z) * theta^2 / (pi/2 - theta)^2 metres at depth z (the angle term vanishes
   for a surface facing the camera; theta is clipped at `max_angle_deg`).
3. **Disparity quantisation**: the sensor measures disparity d = b f / z (baseline b = 7.5 cm,
   native focal length f = 580 px) in steps of 1/8 pixel (Khoshelham and Elberink 2012), so the
   depth it reports is b f / (k / 8) for an integer k: steps of z^2 / (8 b f), about 2.9 mm at
   1 m and 11.5 mm at 2 m. The quantisation adds its variance (step^2 / 12) to the axial
   noise's, a few per cent of sigma_z at the table's distances.
4. **Missing pixels** (no depth: NaN): out of the sensor's range (`min_range`, `max_range`; the
   renderer's far plane, where nothing was hit, is out of range); in a band of `edge_band_px`
   pixels on both sides of a depth discontinuity (the projector's shadow and the matcher's
   failure at occluding borders), each with probability `edge_dropout`; on dark surfaces (they
   absorb the infrared pattern), with a probability that grows as the RGB's luminance L falls
   below `dark_luminance`: dark_dropout x (1 - L / dark_luminance), so black loses
   `dark_dropout` of its pixels and the return fades out gradually, as reflectance does; on
   specular surfaces (bare metal, given by the caller as a
   mask, since the renderer's RGB does not show what is shiny), each with `specular_dropout`.

The dropout probabilities and the edge band are this project's choices, set to look like a
Kinect v1 frame of a tabletop at 320 x 240; the noise and quantisation constants are the
sources'. Missing depth is NaN, never 0: every point lifted from it is NaN, so it can never be
mistaken for a surface at the camera; `valid_depth` is the one test for it.

Sources: C. V. Nguyen, S. Izadi, D. Lovell, "Modeling Kinect Sensor Noise for Improved 3D
Reconstruction and Tracking", 3DIMPVT 2012; K. Khoshelham, S. O. Elberink, "Accuracy and
Resolution of Kinect Depth Data for Indoor Mapping Applications", Sensors 12(2), 2012.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from assistant.scene.camera import Intrinsics


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Boolean mask of the pixels that have a depth (finite and positive); missing depth is NaN."""
    depth = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0)


@dataclass(frozen=True)
class StructuredLightNoise:
    """The constants of a structured-light sensor's error model (defaults: Kinect v1, see the module)."""

    axial_base: float = 0.0012
    """Metres: sigma_z at the reference depth (Nguyen et al. 2012)."""
    axial_quadratic: float = 0.0019
    """Metres per square metre: growth of sigma_z with (z - axial_reference)^2."""
    axial_reference: float = 0.4
    """Metres: the depth of the smallest axial noise."""
    axial_angle: float = 0.0001
    """Metres x sqrt(metres): weight of the angle term theta^2 / (pi/2 - theta)^2 / sqrt(z)."""
    lateral_base_px: float = 0.8
    """Native pixels: sigma_L of a surface facing the camera."""
    lateral_angle_px: float = 0.035
    """Native pixels: weight of theta / (pi/2 - theta) in sigma_L."""
    max_angle_deg: float = 80.0
    """Surface angles are clipped here (the source measured up to about 80 degrees)."""
    native_focal_px: float = 580.0
    """The sensor's own focal length in pixels (640 x 480 infrared image)."""
    baseline: float = 0.075
    """Metres between the infrared projector and camera."""
    subpixel: float | None = 0.125
    """Disparity step in native pixels (None: no quantisation)."""
    min_range: float = 0.4
    max_range: float = 3.5
    """Metres: depth outside [min_range, max_range] is missing."""
    edge_jump: float = 0.04
    """A depth discontinuity: neighbours differing by more than this fraction of the nearer depth."""
    edge_band_px: int = 1
    """Pixels on each side of a discontinuity that may lose their depth."""
    edge_dropout: float = 0.5
    dark_luminance: float = 30.0
    """RGB luminance (0-255) below which a surface starts to lose depth."""
    dark_dropout: float = 0.8
    """Probability of losing a black (luminance 0) pixel; it falls linearly to 0 at `dark_luminance`."""
    specular_dropout: float = 0.3

    def axial_sigma(self, z: np.ndarray, theta: np.ndarray | float = 0.0) -> np.ndarray:
        """Standard deviation (metres) of the axial noise at depth z (metres) and surface angle theta (radians)."""
        z = np.asarray(z, float)
        theta = np.minimum(np.asarray(theta, float), math.radians(self.max_angle_deg))
        angle = theta**2 / (math.pi / 2 - theta) ** 2
        return self.axial_base + self.axial_quadratic * (z - self.axial_reference) ** 2 \
            + self.axial_angle / np.sqrt(np.maximum(z, 1e-6)) * angle

    def lateral_sigma_px(self, theta: np.ndarray | float, focal_px: float) -> np.ndarray:
        """Standard deviation of the lateral noise in pixels of an image whose focal length is `focal_px`."""
        theta = np.minimum(np.asarray(theta, float), math.radians(self.max_angle_deg))
        native = self.lateral_base_px + self.lateral_angle_px * theta / (math.pi / 2 - theta)
        return native * focal_px / self.native_focal_px

    def quantisation_step(self, z: np.ndarray | float) -> np.ndarray:
        """Metres between neighbouring depths the sensor can report near depth z (0 without quantisation)."""
        if self.subpixel is None:
            return np.zeros_like(np.asarray(z, float))
        return np.asarray(z, float) ** 2 * self.subpixel / (self.baseline * self.native_focal_px)

    def quantise(self, z: np.ndarray) -> np.ndarray:
        """Depth rounded to the nearest one that a whole number of disparity steps gives."""
        if self.subpixel is None:
            return np.asarray(z, float)
        bf = self.baseline * self.native_focal_px
        with np.errstate(divide="ignore", invalid="ignore"):
            steps = np.maximum(np.rint(bf / np.asarray(z, float) / self.subpixel), 1.0)
            return bf / (steps * self.subpixel)

    def apply(self, depth: np.ndarray, rgb: np.ndarray, intrinsics: Intrinsics, rng: np.random.Generator,
              specular: np.ndarray | None = None) -> np.ndarray:
        """The depth image (float32, NaN where missing) this sensor reports for the exact `depth`.

        `rgb` (uint8 (H, W, 3)) marks the dark surfaces; `specular` (boolean (H, W)) the shiny ones.
        """
        exact = np.asarray(depth, float)
        height, width = exact.shape
        theta = surface_angles(exact, intrinsics)

        # 1. lateral: the depth of a neighbour, shifted by a rounded Gaussian
        sigma_px = self.lateral_sigma_px(theta, intrinsics.fx)
        v, u = np.mgrid[0:height, 0:width]
        du = np.rint(rng.standard_normal((height, width)) * sigma_px).astype(int)
        dv = np.rint(rng.standard_normal((height, width)) * sigma_px).astype(int)
        source_v, source_u = np.clip(v + dv, 0, height - 1), np.clip(u + du, 0, width - 1)
        shifted, shifted_theta = exact[source_v, source_u], theta[source_v, source_u]

        # 2. axial Gaussian, 3. disparity quantisation
        noisy = shifted + rng.standard_normal((height, width)) * self.axial_sigma(shifted, shifted_theta)
        noisy = self.quantise(np.maximum(noisy, 1e-3))

        # 4. missing pixels
        missing = (noisy < self.min_range) | (noisy > self.max_range) | (exact > self.max_range)
        draws = rng.random((height, width))
        missing |= edge_band(exact, self.edge_jump, self.edge_band_px) & (draws < self.edge_dropout)
        draws = rng.random((height, width))
        missing |= draws < self.dark_dropout * np.clip(1.0 - luminance(rgb) / self.dark_luminance, 0.0, 1.0)
        draws = rng.random((height, width))
        if specular is not None:
            missing |= np.asarray(specular, bool) & (draws < self.specular_dropout)
        return np.where(missing, np.nan, noisy).astype(np.float32)


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 601 luma of an RGB image, 0-255 (float)."""
    rgb = np.asarray(rgb, float)
    return 0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2]


def surface_angles(depth: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Angle (radians) between each pixel's surface normal (from depth gradients) and its line of sight."""
    z = np.asarray(depth, float)
    v, u = np.mgrid[0:z.shape[0], 0:z.shape[1]]
    points = np.stack([(u - intrinsics.cx) * z / intrinsics.fx, (v - intrinsics.cy) * z / intrinsics.fy, z], axis=-1)
    along_u = np.gradient(points, axis=1)
    along_v = np.gradient(points, axis=0)
    normal = np.cross(along_u, along_v)
    norm = np.linalg.norm(normal, axis=-1) * np.linalg.norm(points, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cosine = np.abs(np.sum(normal * points, axis=-1)) / norm
    return np.arccos(np.clip(np.nan_to_num(cosine, nan=0.0), 0.0, 1.0))


def edge_band(depth: np.ndarray, jump: float, band_px: int) -> np.ndarray:
    """Boolean (H, W): pixels within `band_px` of a depth discontinuity (a relative jump above `jump`)."""
    z = np.asarray(depth, float)
    edges = np.zeros(z.shape, bool)
    for axis in (0, 1):
        a = np.take(z, np.arange(z.shape[axis] - 1), axis=axis)
        b = np.take(z, np.arange(1, z.shape[axis]), axis=axis)
        step = np.abs(a - b) > jump * np.minimum(a, b)
        if axis == 0:
            edges[:-1] |= step
            edges[1:] |= step
        else:
            edges[:, :-1] |= step
            edges[:, 1:] |= step
    if band_px > 1:
        size = 2 * (band_px - 1) + 1
        edges = cv2.dilate(edges.astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool)
    return edges


KINECT_V1 = StructuredLightNoise()
"""The Kinect v1 / Asus Xtion model of the module docstring."""
