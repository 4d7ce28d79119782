"""The teacher field cache: RelNet's hallucination posteriors at every grid cell, computed once.

RelNet is frozen while it supervises Spatial-RelNet and implants sit on the stride-8 grid, so for
an (image, reference, subject) the posterior at every cell is a fixed (6, H/8, W/8) tensor.
Spatial-RelNet training then looks the posterior of a sampled location up instead of running
RelNet's head (and, in the default FOLLOW mask mode, its stem) for every sample.

Layout of a cache folder (format "assistant-teacher-cache/1"):

    manifest.json          format, checkpoint (path, step, config), teacher, mask mode, slice size,
                           implant operation, grid, dtype, the dataset folder, images done,
                           complete flag
    fields/<image_id>.npz  fields (P, 6, Hf, Wf) in `dtype`, references (P,) and subjects (P,)
                           object names; pair p is "subject p implanted for reference p"

Which pairs: every ordered pair (reference, subject) of distinct visible objects of the image,
or at most `pairs_per_image` of them (a seeded choice, for a cheaper cache). An image's file is
written atomically once all its pairs are done, so an interrupted build resumes where it stopped.
Each image is one item of an `assistant.executors.Executor` (here, a local pool, or a Ray task
that loads the teacher once per worker process); the files carry no time stamp, so the same
settings give the same bytes whichever executor made them.

Teacher: "implant" (the paper's method: `Hallucinator`, implanting the subject's features) or
"paste" (the paper's baseline: `Paster`, pasting the subject's pixels into the RGB image; its
subject mask always follows, and it has no slice). A manifest without the key predates the
choice and means "implant"; one without "implant_op" means "add" (the paper's summation; "replace"
and "max" are the ablations of `hallucination.ImplantOp`). "oracle" is no RelNet at all but a
diagnostic: the relation oracle's clarity on the same grid (`oracle_fields.py`), the field a
perfect graded RelNet would give;
"oracle_anywhere" the same at every pixel, not only on the seen free surface. They need no
checkpoint, and their manifest's checkpoint and relnet are null.

Precision: float16 by default (fields are probabilities; the rounding error is below 5e-4 and
halves the size); `dtype="float32"` stores exactly what the on-the-fly computation gives.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from assistant.dataset.format import Dataset, read_versioned_manifest, write_json_atomic
from assistant.errors import DatasetError, UsageError
from assistant.executors import Executor, LocalExecutor
from assistant.models.checkpoint import load_relnet
from assistant.models.hallucination import IMPLANT_BATCH, Hallucinator, ImplantOp, MaskMode
from assistant.models.paste import Paster, subject_pixels
from assistant.models.relnet import RelNet, RelNetConfig
from assistant.models.relnet_input import encode, input_boxes, resize_rgb
from assistant.outputs import write_npz_atomic
from assistant.training.oracle_fields import OracleFields

CACHE_FORMAT = "assistant-teacher-cache/1"
RELNET_TEACHERS = ("implant", "paste")
"""Teachers that ask a RelNet (the ones `hallucinate` can draw)."""
ORACLE_TEACHERS = ("oracle", "oracle_anywhere")
"""Diagnostics, not RelNets: the oracle's field on the free surface, or at every pixel (`oracle_fields.py`)."""
TEACHERS = RELNET_TEACHERS + ORACLE_TEACHERS
_MANIFEST_DEFAULTS = {"teacher": "implant", "implant_op": ImplantOp.ADD.value}
"""Values of manifest keys added after format /1 was fixed, for manifests written before them."""


@dataclass(frozen=True)
class CacheRequest:
    data: Path
    checkpoint: Path | None
    out: Path
    mask_mode: MaskMode = MaskMode.FOLLOW
    slice_size: tuple[int, int] | None = None
    pairs_per_image: int | None = None
    max_images: int | None = None
    dtype: str = "float16"
    seed: int = 0
    threads: int = 2
    batch: int = IMPLANT_BATCH
    teacher: str = "implant"
    implant_op: ImplantOp = ImplantOp.ADD


def image_pairs(record, limit: int | None, seed: int) -> list[tuple[str, str]]:
    """(reference, subject) pairs of an image: all ordered pairs, or a seeded subset of `limit`."""
    names = [o.name for o in record.objects]
    pairs = [(r, s) for r in names for s in names if r != s]
    if limit is not None and len(pairs) > limit:
        rng = np.random.default_rng([seed, record.scene, record.view])
        pairs = [pairs[i] for i in sorted(rng.choice(len(pairs), size=limit, replace=False))]
    return pairs


def check_teacher(teacher: str, mask_mode: MaskMode, slice_size: tuple[int, int] | None,
                  implant_op: ImplantOp = ImplantOp.ADD) -> None:
    """UsageError for an unknown teacher or implant-only settings given to another teacher."""
    if teacher not in TEACHERS:
        raise UsageError(f"teacher {teacher!r}: use one of {', '.join(TEACHERS)}")
    if teacher != "implant" and (MaskMode(mask_mode) is not MaskMode.FOLLOW or slice_size is not None
                                 or ImplantOp(implant_op) is not ImplantOp.ADD):
        raise UsageError(f"--mask-mode, --slice-size and --implant belong to the implant teacher; the {teacher} "
                         "teacher implants no features (leave them at their defaults)")


def pair_teacher(model: RelNet, dataset: Dataset, record, reference: str, subject: str, teacher: str = "implant",
                 mask_mode: MaskMode = MaskMode.FOLLOW, slice_size: tuple[int, int] | None = None,
                 batch: int = IMPLANT_BATCH, rgb: np.ndarray | None = None, segmentation: np.ndarray | None = None,
                 implant_op: ImplantOp = ImplantOp.ADD) -> Hallucinator | Paster:
    """The posterior source of one (image, reference, subject): implant features or paste pixels.

    `rgb` (at input resolution) and `segmentation` may be passed in to share them across pairs.
    """
    cfg = model.config
    rgb = resize_rgb(dataset.rgb(record.image_id), cfg) if rgb is None else rgb
    names = [o.name for o in record.objects]
    boxes = {o.name: o.box for o in record.objects}
    subject_box, reference_box = input_boxes([boxes[subject], boxes[reference]], dataset.manifest.width,
                                             dataset.manifest.height, cfg)
    if teacher == "paste":
        segmentation = dataset.segmentation(record.image_id) if segmentation is None else segmentation
        pixels = subject_pixels(segmentation, names.index(subject) + 1, subject_box, cfg)
        return Paster(model, rgb, pixels, subject_box, reference_box, batch=batch)
    x = encode(rgb, reference_box, subject_box, cfg)
    return Hallucinator(model, x, subject_box, mask_mode, slice_size, batch=batch, op=implant_op)


def image_fields(model: RelNet, dataset: Dataset, record, pairs: list[tuple[str, str]], mask_mode: MaskMode,
                 slice_size: tuple[int, int] | None, batch: int = IMPLANT_BATCH, teacher: str = "implant",
                 implant_op: ImplantOp = ImplantOp.ADD) -> np.ndarray:
    """(P, 6, Hf, Wf) float32 fields of the given pairs of one image, from the implant or paste teacher."""
    check_teacher(teacher, mask_mode, slice_size, implant_op)
    cfg = model.config
    rgb = resize_rgb(dataset.rgb(record.image_id), cfg)
    segmentation = dataset.segmentation(record.image_id) if teacher == "paste" else None
    out = []
    for reference, subject in pairs:
        out.append(pair_teacher(model, dataset, record, reference, subject, teacher, mask_mode, slice_size, batch,
                                rgb=rgb, segmentation=segmentation, implant_op=implant_op).field().numpy())
    hf, wf = cfg.feature_size
    return np.stack(out) if out else np.zeros((0, 6, hf, wf), np.float32)


def build_teacher_cache(request: CacheRequest, progress: bool = True, executor: Executor | None = None) -> dict:
    """Compute (or resume) a cache, one image per item of `executor` (default: here); a report with counts and
    timings. Every item computes its fields with `request.threads` torch threads, so the files are the same
    bytes whichever executor made them."""
    if request.dtype not in ("float16", "float32"):
        raise UsageError(f"--dtype {request.dtype}: use float16 or float32")
    check_teacher(request.teacher, request.mask_mode, request.slice_size, request.implant_op)
    if request.teacher in ORACLE_TEACHERS and request.checkpoint is not None:
        raise UsageError(f"--teacher {request.teacher} asks no RelNet; leave out --relnet-weights")
    setup = _CacheSetup(replace(request, data=Path(request.data).resolve(), out=Path(request.out).resolve(),
                                checkpoint=Path(request.checkpoint).resolve() if request.checkpoint else None))
    state = setup.keep(_cache_state(request))  # here too, with the paths as given: the manifest names them
    try:
        return _fill_cache(request, state, setup, {
            "format": CACHE_FORMAT, "checkpoint": state.checkpoint, "checkpoint_step": state.step,
            "relnet": state.relnet, "teacher": request.teacher, "mask_mode": MaskMode(request.mask_mode).value,
            "slice_size": list(request.slice_size) if request.slice_size else None,
            "implant_op": ImplantOp(request.implant_op).value,
            "grid": list(state.grid), "dtype": request.dtype, "data": str(request.data),
            "pairs_per_image": request.pairs_per_image, "seed": request.seed, "complete": False,
        }, progress, executor or LocalExecutor())
    finally:
        setup.close()


@dataclass
class _CacheState:
    """What every image of one cache build shares, in one process: the dataset and the teacher."""

    dataset: Dataset
    fields_of: Callable
    grid: tuple[int, int]
    checkpoint: str | None
    step: int | None
    relnet: dict | None
    oracle: OracleFields | None = None


class _CacheSetup:
    """Builds a `_CacheState` once per process: the driver's is kept (a local run builds it once), a copy sent to
    a worker process (Ray, a pool) builds its own there."""

    def __init__(self, request: CacheRequest) -> None:
        self.request = request
        self._state: _CacheState | None = None

    def __getstate__(self) -> dict:
        return {"request": self.request, "_state": None}

    def keep(self, state: _CacheState) -> _CacheState:
        """Use `state` (built here) in this process."""
        self._state = state
        return state

    def __call__(self) -> _CacheState:
        if self._state is None:
            self._state = _cache_state(self.request)
        return self._state

    def close(self) -> None:
        if self._state is not None and self._state.oracle is not None:
            self._state.oracle.close()
        self._state = None


def _cache_state(request: CacheRequest) -> _CacheState:
    torch.set_num_threads(max(1, request.threads))
    dataset = Dataset(request.data)
    if request.teacher in ORACLE_TEACHERS:
        oracle = OracleFields(dataset, RelNetConfig().feature_size, anywhere=request.teacher == "oracle_anywhere")
        return _CacheState(dataset, oracle.image_fields, oracle.grid, None, None, None, oracle)
    model, meta = load_relnet(request.checkpoint)  # None: the shipped RelNet

    def fields_of(record, pairs):
        return image_fields(model, dataset, record, pairs, request.mask_mode, request.slice_size, request.batch,
                            request.teacher, request.implant_op)
    return _CacheState(dataset, fields_of, model.config.feature_size, meta["path"], meta.get("step"),
                       model.config.to_json())


def _cache_image(state: _CacheState, job: tuple[CacheRequest, str]) -> int:
    """One item: the fields of every pair of one image, written atomically; the number of pairs."""
    request, image_id = job
    record = state.dataset.record_by_id(image_id)
    pairs = image_pairs(record, request.pairs_per_image, request.seed)
    fields = state.fields_of(record, pairs)
    write_npz_atomic(Path(request.out) / "fields" / f"{image_id}.npz", fields=fields.astype(request.dtype),
                     references=np.array([r for r, _ in pairs], dtype=str),
                     subjects=np.array([s for _, s in pairs], dtype=str))
    return len(pairs)


def _fill_cache(request: CacheRequest, state: _CacheState, setup: _CacheSetup, manifest: dict, progress: bool,
                executor: Executor) -> dict:
    out = Path(request.out)
    (out / "fields").mkdir(parents=True, exist_ok=True)
    old = _read_manifest(out)
    if old is not None:
        keys = ("checkpoint", "checkpoint_step", "relnet", "teacher", "mask_mode", "slice_size", "implant_op", "dtype",
                "data", "pairs_per_image", "seed")
        differ = [k for k in keys if old.get(k, _MANIFEST_DEFAULTS.get(k)) != manifest[k]]
        if differ:
            raise UsageError(f"{out} holds a teacher cache made with other settings ({', '.join(differ)}); "
                             "use another --out or delete it")
    write_json_atomic(out / "manifest.json", {**manifest, "images": 0})
    dataset = state.dataset
    ids = dataset.image_ids[:request.max_images] if request.max_images else dataset.image_ids
    resumed = damaged = 0
    todo = []
    for image_id in ids:
        path = out / "fields" / f"{image_id}.npz"
        if path.exists():
            try:
                read_field_file(path)
                resumed += 1
                continue
            except DatasetError as error:  # a torn or poisoned file is made again, and said so
                tqdm.write(f"note: {error}; making it again", file=sys.stderr)
                damaged += 1
        todo.append(image_id)
    worker_request = setup.request
    t0 = time.perf_counter()
    pairs_total = 0
    bar = tqdm(total=len(ids), initial=resumed, desc="teacher cache", unit="img", disable=not progress,
               dynamic_ncols=True)
    if executor.name != "local":
        bar.set_postfix_str(executor.describe())
    try:
        for _, pairs in executor.map(_cache_image, [(worker_request, i) for i in todo], setup=setup,
                                     cpus=request.threads):
            pairs_total += pairs
            bar.update(1)
    finally:
        bar.close()
    made = len(todo)
    seconds = time.perf_counter() - t0
    complete = bool(dataset.manifest.complete) and not request.max_images
    write_json_atomic(out / "manifest.json", {**manifest, "images": made + resumed, "complete": complete})
    return {"out": str(out), "teacher": request.teacher, "images_made": made, "images_resumed": resumed,
            "images_remade": damaged,
            "pairs_made": pairs_total, "seconds": round(seconds, 2),
            "seconds_per_pair": round(seconds / pairs_total, 4) if pairs_total else None,
            "complete": complete}


def read_field_file(path: Path) -> tuple[np.ndarray, list[str], list[str]]:
    """(fields, references, subjects) of one image's file; a DatasetError naming the file when it is damaged.

    Damaged means: not a readable npz (truncated, empty, foreign), a missing array, a fields array
    that is not (pairs, 6, H, W) with one reference and one subject per pair, or a value that is
    not finite (a NaN field would train a network to NaN without saying where it came from).
    """
    try:
        with np.load(path) as data:
            fields, references, subjects = data["fields"], data["references"].tolist(), data["subjects"].tolist()
    except Exception as error:  # numpy raises many types for a truncated or foreign file
        raise DatasetError(f"teacher-cache file {path} is damaged ({type(error).__name__}: {error}); rerun the same "
                           "`assistant cache teacher` command to rebuild it") from None
    if fields.ndim != 4 or fields.shape[1] != 6 or not len(references) == len(subjects) == len(fields):
        raise DatasetError(f"teacher-cache file {path} holds fields of shape {fields.shape} for {len(references)} "
                           "pairs; rerun the same `assistant cache teacher` command to rebuild it")
    if not np.all(np.isfinite(fields)):
        raise DatasetError(f"teacher-cache file {path} holds non-finite values (NaN or inf); rerun the same "
                           "`assistant cache teacher` command to rebuild it")
    return fields, [str(r) for r in references], [str(s) for s in subjects]


def _read_manifest(folder: Path) -> dict | None:
    return read_versioned_manifest(folder, CACHE_FORMAT, "teacher cache", "rebuild it into an empty folder")


class TeacherCache:
    """Read access: `field(image_id, reference, subject)` -> (6, Hf, Wf) float32; `lookup` at cells."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        manifest = _read_manifest(self.folder)
        if manifest is None:
            raise DatasetError(f"{self.folder} holds no teacher cache; build one with: assistant cache teacher ...")
        self.manifest = manifest
        self._loaded: dict[str, tuple[np.ndarray, dict[tuple[str, str], int]]] = {}

    @property
    def teacher(self) -> str:
        """"implant", "paste" or "oracle": which teacher computed the fields (older caches: implant)."""
        return self.manifest.get("teacher", _MANIFEST_DEFAULTS["teacher"])

    @property
    def implant_op(self) -> str:
        """"add", "replace" or "max": how an implant teacher combined the features (older caches: add)."""
        return self.manifest.get("implant_op", _MANIFEST_DEFAULTS["implant_op"])

    def _image(self, image_id: str):
        if image_id not in self._loaded:
            path = self.folder / "fields" / f"{image_id}.npz"
            if not path.exists():
                raise DatasetError(f"the teacher cache {self.folder} has no fields for image {image_id}")
            fields, references, subjects = read_field_file(path)
            self._loaded[image_id] = (fields, {(r, s): i for i, (r, s) in enumerate(zip(references, subjects))})
        return self._loaded[image_id]

    def entries(self) -> list[tuple[str, str, str]]:
        """Every cached (image_id, reference, subject), in image order."""
        out = []
        for path in sorted((self.folder / "fields").glob("*.npz")):
            if path.name.endswith(".tmp.npz"):
                continue
            _, references, subjects = read_field_file(path)
            out.extend((path.stem, r, s) for r, s in zip(references, subjects))
        return out

    def field(self, image_id: str, reference: str, subject: str) -> np.ndarray:
        fields, index = self._image(image_id)
        try:
            return fields[index[(reference, subject)]].astype(np.float32)
        except KeyError:
            raise DatasetError(f"the teacher cache has no pair (reference {reference!r}, subject {subject!r}) "
                               f"for image {image_id}") from None

    def lookup(self, image_id: str, reference: str, subject: str, cells: np.ndarray) -> np.ndarray:
        """(N, 6) posteriors at cells (N, 2) of (u, v)."""
        fields, index = self._image(image_id)
        f = fields[index[(reference, subject)]]
        cells = np.asarray(cells)
        return f[:, cells[:, 1], cells[:, 0]].T.astype(np.float32)


def benchmark_cache(request: CacheRequest, examples: int = 5, cells_per_example: int = 120, seed: int = 0) -> dict:
    """Seconds per sampled location: hallucinating on the fly vs looking it up in the built cache.

    Mirrors Spatial-RelNet training: for each of `examples` random cached (image, reference,
    subject), `cells_per_example` random cells (the paper: 20 samples x 6 maps = 120), computed
    in one batch with the same frozen RelNet, teacher and mask mode as the cache, and read from it.
    """
    torch.set_num_threads(max(1, request.threads))
    cache = TeacherCache(request.out)
    if cache.teacher not in RELNET_TEACHERS:
        raise UsageError(f"--benchmark times a RelNet teacher against its cache; the {cache.teacher} teacher has none")
    dataset = Dataset(request.data)
    model, _ = load_relnet(request.checkpoint)
    cfg = model.config
    hf, wf = cfg.feature_size
    rng = np.random.default_rng(seed)
    done = sorted(p.stem for p in (Path(request.out) / "fields").glob("*.npz"))
    chosen = []
    for image_id in rng.permutation(done):
        with np.load(Path(request.out) / "fields" / f"{image_id}.npz") as data:
            if len(data["references"]):
                i = int(rng.integers(len(data["references"])))
                chosen.append((str(image_id), str(data["references"][i]), str(data["subjects"][i])))
        if len(chosen) == examples:
            break
    if not chosen:
        raise DatasetError(f"{request.out} holds no cached pairs to benchmark")
    live_s = cached_s = 0.0
    worst = 0.0
    for image_id, reference, subject in chosen:
        cells = np.stack([rng.integers(0, wf, cells_per_example), rng.integers(0, hf, cells_per_example)], axis=1)
        record = dataset.record_by_id(image_id)
        t0 = time.perf_counter()
        teacher = pair_teacher(model, dataset, record, reference, subject, cache.teacher,
                               MaskMode(cache.manifest["mask_mode"]),
                               tuple(cache.manifest["slice_size"]) if cache.manifest["slice_size"] else None,
                               batch=request.batch, implant_op=ImplantOp(cache.implant_op))
        live = teacher.posteriors(torch.from_numpy(cells)).numpy()
        live_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        fresh = TeacherCache(request.out)  # cold: includes opening the image's .npz
        looked_up = fresh.lookup(image_id, reference, subject, cells)
        cached_s += time.perf_counter() - t0
        worst = max(worst, float(np.abs(looked_up - live).max()))
    n = len(chosen) * cells_per_example
    return {"examples": len(chosen), "cells_per_example": cells_per_example,
            "on_the_fly_ms_per_location": round(1e3 * live_s / n, 4), "cached_ms_per_location": round(1e3 * cached_s / n, 5),
            "speedup": round(live_s / max(cached_s, 1e-12), 1), "max_abs_difference": worst,
            "mask_mode": cache.manifest["mask_mode"], "teacher": cache.teacher}
