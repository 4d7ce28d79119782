"""The on-disk dataset: versioned manifest, one annotation record per image, and a reader.

Layout of a dataset folder (format "assistant-dataset/1"):

    manifest.json               format, split, seed, sizes, completeness, relation counts
    scenes/000012.json          the settled scene as a scene file (written last: marks the scene done)
    images/000012_0.png         RGB, view 0 of scene 12
    depth/000012_0.png          uint16 depth along the optical axis, in units of DEPTH_SCALE metres
    segmentation/000012_0.png   uint8: 0 background, 255 table, k = objects[k - 1] of the record
    annotations/000012_0.json   an `ImageRecord`
    ground_truth/000012_0.npz   test split only: `ImageGroundTruth` (regions and sprayed points)
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from assistant.errors import DatasetError
from assistant.dataset.ground_truth import ImageGroundTruth
from assistant.perception.boxes import Box
from assistant.relation import Relation
from assistant.scene.camera import Intrinsics, Viewpoint

DATASET_FORMAT = "assistant-dataset/1"
DEPTH_SCALE = 1e-4
"""Metres per unit of the uint16 depth PNGs (0.1 mm; up to 6.5 m)."""
SEGMENTATION_TABLE = 255
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class ObjectRecord:
    """An object visible in an image."""

    name: str
    box: Box
    pixels: int
    position: tuple[float, float, float]
    yaw: float
    container: bool
    support: bool

    def to_json(self) -> dict:
        return {"name": self.name, "box": self.box.to_json(), "pixels": self.pixels,
                "position": [round(v, 5) for v in self.position], "yaw": round(self.yaw, 5),
                "container": self.container, "support": self.support}

    @staticmethod
    def from_json(data: dict) -> "ObjectRecord":
        return ObjectRecord(data["name"], Box.from_json(data["box"]), int(data["pixels"]),
                            tuple(float(v) for v in data["position"]), float(data["yaw"]),
                            bool(data["container"]), bool(data["support"]))


@dataclass(frozen=True)
class PairRecord:
    """The oracle's verdict for one ordered pair of visible objects in one view."""

    subject: str
    reference: str
    relations: tuple[Relation, ...]
    scores: dict[Relation, float]

    def to_json(self) -> dict:
        return {"subject": self.subject, "reference": self.reference,
                "relations": [r.value for r in self.relations],
                "scores": {r.value: round(float(self.scores[r]), 4) for r in Relation}}

    @staticmethod
    def from_json(data: dict) -> "PairRecord":
        return PairRecord(data["subject"], data["reference"], tuple(Relation(r) for r in data["relations"]),
                          {Relation(k): float(v) for k, v in data["scores"].items()})


@dataclass(frozen=True)
class ImageRecord:
    """Everything known about one image: camera, visible objects, pairwise relations."""

    image_id: str
    split: str
    scene: int
    view: int
    viewpoint: Viewpoint
    intrinsics: Intrinsics
    world_T_camera: np.ndarray
    tablecloth: str
    objects: tuple[ObjectRecord, ...]
    pairs: tuple[PairRecord, ...]
    primary: tuple[str, str, Relation]
    """(subject, reference, relation) the scene was built around."""
    has_ground_truth: bool

    def object(self, name: str) -> ObjectRecord:
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise KeyError(name)

    def to_json(self) -> dict:
        return {
            "format": DATASET_FORMAT, "image_id": self.image_id, "split": self.split, "scene": self.scene,
            "view": self.view, "viewpoint": self.viewpoint.to_json(), "intrinsics": self.intrinsics.to_json(),
            "world_T_camera": np.round(self.world_T_camera, 6).tolist(), "tablecloth": self.tablecloth,
            "objects": [o.to_json() for o in self.objects], "pairs": [p.to_json() for p in self.pairs],
            "primary": {"subject": self.primary[0], "reference": self.primary[1], "relation": self.primary[2].value},
            "has_ground_truth": self.has_ground_truth,
        }

    @staticmethod
    def from_json(data: dict) -> "ImageRecord":
        primary = data["primary"]
        return ImageRecord(
            image_id=data["image_id"], split=data["split"], scene=int(data["scene"]), view=int(data["view"]),
            viewpoint=Viewpoint.from_json(data["viewpoint"]), intrinsics=Intrinsics.from_json(data["intrinsics"]),
            world_T_camera=np.array(data["world_T_camera"], float), tablecloth=data["tablecloth"],
            objects=tuple(ObjectRecord.from_json(o) for o in data["objects"]),
            pairs=tuple(PairRecord.from_json(p) for p in data["pairs"]),
            primary=(primary["subject"], primary["reference"], Relation(primary["relation"])),
            has_ground_truth=bool(data["has_ground_truth"]),
        )


@dataclass(frozen=True)
class Manifest:
    """What a dataset folder holds and how it was made."""

    split: str
    seed: int
    scenes: int
    views: int
    width: int
    height: int
    complete: bool = False
    relation_counts: dict[str, int] | None = None
    size_jitter: float = 0.0
    """The generator's `size_jitter` (0: every object at its catalog size; manifests without it)."""
    random_shapes: float = 0.0
    """The generator's `random_shapes` (0: none; manifests without it)."""
    format: str = DATASET_FORMAT

    def settings_match(self, other: "Manifest") -> list[str]:
        """Names of the generation settings that differ (the scene count may grow)."""
        return [name for name in ("split", "seed", "views", "width", "height", "size_jitter", "random_shapes")
                if getattr(self, name) != getattr(other, name)]

    def to_json(self) -> dict:
        return {"format": self.format, "split": self.split, "seed": self.seed, "scenes": self.scenes,
                "views": self.views, "width": self.width, "height": self.height, "complete": self.complete,
                "relation_counts": self.relation_counts or {}} | ({"size_jitter": self.size_jitter} if self.size_jitter else {}) \
            | ({"random_shapes": self.random_shapes} if self.random_shapes else {})


def read_versioned_manifest(folder: Path, expected: str, what: str, fix: str) -> dict | None:
    """`folder/manifest.json` as a dict, None when absent; a DatasetError when unreadable or of another format."""
    path = Path(folder) / "manifest.json"
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise DatasetError(f"{path} is not a readable {what} manifest ({error}); move it away or use another --out") from None
    found = data.get("format") if isinstance(data, dict) else None
    if found != expected:
        raise DatasetError(f"{folder} holds a {what} of format {found!r}, but this version reads and writes "
                           f"{expected!r}; {fix}")
    return data


def read_manifest(folder: Path) -> Manifest | None:
    """The manifest of a dataset folder, None when there is none; errors on other formats."""
    data = read_versioned_manifest(folder, DATASET_FORMAT, "dataset",
                                   "regenerate it into an empty folder (assistant dataset generate --out NEW_DIR ...)")
    if data is None:
        return None
    path = Path(folder) / "manifest.json"
    try:
        return Manifest(split=data["split"], seed=int(data["seed"]), scenes=int(data["scenes"]), views=int(data["views"]),
                        width=int(data["width"]), height=int(data["height"]), complete=bool(data.get("complete", False)),
                        relation_counts=data.get("relation_counts") or {},
                        size_jitter=float(data.get("size_jitter", 0.0)),
                        random_shapes=float(data.get("random_shapes", 0.0)))
    except (KeyError, TypeError, ValueError) as error:
        raise DatasetError(f"{path} is missing field {error}; regenerate the dataset into an empty folder") from None


def write_json_atomic(path: Path, data: dict) -> None:
    """Write JSON so that a reader (or a resumed run) never sees a half-written file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, path)


def write_png_atomic(path: Path, image: np.ndarray) -> None:
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.png")
    if not cv2.imwrite(str(tmp), image):
        raise DatasetError(f"could not write {path}; is the disk full?")
    os.replace(tmp, path)


class Dataset:
    """Read access to a dataset folder (any split)."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        manifest = read_manifest(self.folder)
        if manifest is None:
            raise DatasetError(f"{self.folder} holds no dataset (no manifest.json); "
                               "make one with: assistant dataset generate --out DIR ...")
        self.manifest = manifest
        self.image_ids = sorted(p.stem for p in (self.folder / "annotations").glob("*.json")
                                if (self.folder / "scenes" / f"{p.stem.split('_')[0]}.json").exists())

    def __len__(self) -> int:
        return len(self.image_ids)

    def record(self, index: int) -> ImageRecord:
        return self.record_by_id(self.image_ids[index])

    def record_by_id(self, image_id: str) -> ImageRecord:
        return ImageRecord.from_json(json.loads((self.folder / "annotations" / f"{image_id}.json").read_text()))

    def records(self):
        for image_id in self.image_ids:
            yield self.record_by_id(image_id)

    def rgb(self, image_id: str) -> np.ndarray:
        image = cv2.imread(str(self.folder / "images" / f"{image_id}.png"), cv2.IMREAD_COLOR)
        if image is None:
            raise DatasetError(f"image {image_id} is missing from {self.folder}")
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)

    def depth(self, image_id: str) -> np.ndarray:
        raw = cv2.imread(str(self.folder / "depth" / f"{image_id}.png"), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise DatasetError(f"depth {image_id} is missing from {self.folder}")
        return raw.astype(np.float32) * DEPTH_SCALE

    def segmentation(self, image_id: str) -> np.ndarray:
        raw = cv2.imread(str(self.folder / "segmentation" / f"{image_id}.png"), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise DatasetError(f"segmentation {image_id} is missing from {self.folder}")
        return raw

    def ground_truth(self, image_id: str) -> ImageGroundTruth:
        path = self.folder / "ground_truth" / f"{image_id}.npz"
        if not path.exists():
            raise DatasetError(f"{self.folder} has no ground truth for {image_id}; only test splits carry it")
        return ImageGroundTruth.load(path)
