"""The shipped weights' recipe as one resumable chain of `assistant` commands.

The shipped Spatial-RelNet is the end of a chain: three datasets, three RelNet trainings (the
paper's six-way model, then graded outputs, then random shapes), four teacher caches, two
Spatial-RelNet trainings and an export. The RelNet with an ImageNet stream beside the ResNet
and its equal-schedule control without ImageNet follow; the first, carried on for a second
schedule, then a third and a fourth at larger inputs, is the shipped RelNet, exported; then both
tables. Written out by hand that is twenty-two commands whose
outputs feed each other, which nobody retypes correctly; `shipped_weights_recipe` is the chain as
data, with the settings of the model card, and `run_recipe` carries it out.

Each stage is one `assistant` command line, so `--dry-run` prints exactly what would run and a
stage can be rerun by hand. A stage is done when its marker (`WORK/.recipe/NAME.json`, written
after the command returns 0) exists; rerunning the recipe skips done stages, resumes an
interrupted training from its last checkpoint (`--resume`) and lets datasets and caches resume
by themselves. A marker records the stage's settings: rerunning with others (say `--quick` over a
full run) is refused instead of mixing two recipes in one folder. Markers are not invalidated
downstream (a cache does not know which teacher filled it), so a stage is redone in a new folder.

Which checkpoint of a Spatial-RelNet run goes on is decided as in the model card: the kept one
with the lowest validation dense error (`best_kept_checkpoint`), looked up when the next stage
starts, since it is not known before.
"""

from __future__ import annotations

import json
import os
import shlex
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from assistant.errors import AssistantError, UsageError


@dataclass(frozen=True)
class RecipeScale:
    """How big each stage is. The defaults are the model card's; `QUICK_SCALE` checks the chain in minutes."""

    train_scenes: int = 1500
    val_scenes: int = 150
    test_scenes: int = 105
    relnet_steps: int = 6000
    relnet_batch: int = 32
    relnet_warmup: int = 500
    finetune_steps: int = 1500
    finetune_warmup: int = 100
    relnet_checkpoint_every: int = 250
    relnet_val_limit: int = 2000
    imagenet_relnet_steps: int = 1500
    imagenet_relnet_warmup: int = 100
    imagenet_more_steps: int = 2500
    """The second schedule of the ImageNet RelNet (from the first one's end)."""
    imagenet_192_steps: int = 1500
    """The third schedule, at 192 x 144 (from the second one's end)."""
    imagenet_256_steps: int = 1000
    """The fourth, at 256 x 192 (from the third one's end): the shipped RelNet."""
    cache_images: int = 600
    shapes_cache_images: int = 800
    val_cache_images: int = 100
    spatial_steps: int = 6000
    shapes_spatial_steps: int = 3000
    spatial_batch: int = 16
    spatial_checkpoint_every: int = 250


QUICK_SCALE = RecipeScale(train_scenes=6, val_scenes=3, test_scenes=2, relnet_steps=4, relnet_batch=8,
                          relnet_warmup=1, imagenet_relnet_steps=2, imagenet_relnet_warmup=1, imagenet_more_steps=2,
                          imagenet_192_steps=2, imagenet_256_steps=2, finetune_steps=2,
                          finetune_warmup=1, relnet_checkpoint_every=2,
                          relnet_val_limit=16, cache_images=3, shapes_cache_images=3, val_cache_images=2,
                          spatial_steps=6, shapes_spatial_steps=4, spatial_batch=2, spatial_checkpoint_every=2)
"""Every stage at toy size: the same commands and hand-overs, for tests and a first try (minutes)."""


@dataclass(frozen=True)
class BestKept:
    """Stands for the best kept checkpoint of a Spatial-RelNet run until the stage that needs it starts."""

    run: Path

    def __str__(self) -> str:
        return f"<best kept checkpoint of {self.run}>"


Arg = str | BestKept
RUN_PLACE_OPTIONS = ("--threads", "--executor", "--ray-address")
"""Options of a stage that change where and how fast it runs, not what it makes (left out of its settings)."""


@dataclass(frozen=True)
class Stage:
    """One `assistant` command of the recipe; `run` is its training folder when it can `--resume`."""

    name: str
    summary: str
    args: tuple[Arg, ...]
    run: Path | None = None

    def shell(self) -> str:
        """The command line as a shell would take it (placeholders left in for `--dry-run`)."""
        return shlex.join(["assistant", *(str(a) for a in self.args)])

    def settings(self) -> list[str]:
        """What must not change between a stage's first run and its resumption: the args but those that say where
        and how fast it runs (`--threads N`, `--executor E`, `--ray-address A`), which give the same results."""
        args = [str(a) for a in self.args]
        return [a for i, a in enumerate(args)
                if a not in RUN_PLACE_OPTIONS and (i == 0 or args[i - 1] not in RUN_PLACE_OPTIONS)]

    def argv(self) -> list[str]:
        """The args with every placeholder resolved, plus `--resume` where a training is under way."""
        argv = [str(best_kept_checkpoint(a.run)) if isinstance(a, BestKept) else a for a in self.args]
        if self.run is not None and (self.run / "last.pt").exists():
            argv.append("--resume")
        return argv


OLD_SPELLINGS = {("cache", "teacher"): {"--checkpoint": "--relnet-weights", "--max-images": "--limit"},
                 ("train", "relnet"): {"--max-images": "--limit"},
                 ("train", "spatial"): {"--max-examples": "--limit"},
                 ("export", "relnet"): {"--out": "--out-file"},
                 ("export", "spatial"): {"--out": "--out-file"}}
"""Per command, the flags a stage marker may hold under an earlier name (docs/cli.md, "Old names")."""


def current_spelling(settings: list[str]) -> list[str]:
    """A marker's settings with each renamed flag under its current name, so a work folder begun before a
    rename resumes (the stage would make the same thing) instead of being refused as done otherwise."""
    renames = OLD_SPELLINGS.get(tuple(settings[:2]), {})
    return [renames.get(a, a) for a in settings]


def shipped_weights_recipe(work: Path, scale: RecipeScale = RecipeScale(), threads: int = 2,
                           shipped: Path | None = None, executor: tuple[str, ...] = ()) -> list[Stage]:
    """The model card's chain under `work`: datasets, teachers, caches, Spatial-RelNet, export, evaluation.

    `shipped`: weights to compare the result with in the last stage (the package's, by default).
    `executor`: options for the stages made of independent items (datasets and caches), e.g.
    `("--executor", "ray")`; a done stage stays done whatever executor made it.
    """
    s, t = scale, str(threads)
    train, val, shapes, test = work / "data/train", work / "data/val", work / "data/train_shapes", work / "data/test"
    relnet_full, relnet_graded, relnet_shapes = work / "relnet_full", work / "relnet_graded", work / "relnet_shapes_graded"
    spatial_graded, spatial_shapes = work / "spatial_graded", work / "spatial_shapes"
    relnet_imagenet, relnet_scratch = work / "relnet_imagenet", work / "relnet_no_imagenet"
    relnet_more, relnet_192 = work / "relnet_imagenet_more", work / "relnet_imagenet_192"
    relnet_shipped = work / "relnet_imagenet_256"
    exported, exported_relnet = work / "spatial_relnet.pt", work / "relnet.pt"
    if shipped is None:
        from assistant.models.spatial_weights import SHIPPED_WEIGHTS
        shipped = SHIPPED_WEIGHTS

    def generate(name: str, scenes: int, seed: int, split: str, out: Path, *extra: str) -> Stage:
        return Stage(name, f"{split} images ({scenes} scenes x 3 views)",
                     ("dataset", "generate", "--scenes", str(scenes), "--views", "3", "--seed", str(seed),
                      "--split", split, *extra, "--out", str(out), *executor))

    def relnet(name: str, summary: str, source: Path, out: Path, steps: int, warmup: int, lr: str,
               *extra: str) -> Stage:
        return Stage(name, summary, ("train", "relnet", "--data", str(source), "--val", str(val), "--out", str(out),
                                     "--steps", str(steps), "--batch", str(s.relnet_batch), "--lr", lr,
                                     "--warmup", str(warmup), "--checkpoint-every", str(s.relnet_checkpoint_every),
                                     "--val-limit", str(s.relnet_val_limit), *extra, "--threads", t), run=out)

    def cache(name: str, source: Path, teacher: Path, out: Path, images: int) -> Stage:
        return Stage(name, f"teacher fields of {images} images of {source.name} (implanted features)",
                     ("cache", "teacher", "--data", str(source), "--relnet-weights", str(teacher / "last.pt"),
                      "--out", str(out), "--pairs-per-image", "1", "--limit", str(images), "--threads", t,
                      *executor))

    def spatial(name: str, summary: str, source: Path, caches: str, out: Path, steps: int,
                *extra: Arg) -> Stage:
        return Stage(name, summary, ("train", "spatial", "--data", str(source),
                                     "--cache", str(work / f"cache/{caches}_train"), "--val", str(val),
                                     "--val-cache", str(work / f"cache/{caches}_val"), "--out", str(out),
                                     "--steps", str(steps), "--batch", str(s.spatial_batch),
                                     "--checkpoint-every", str(s.spatial_checkpoint_every), *extra,
                                     "--threads", t), run=out)

    return [
        generate("data_train", s.train_scenes, 1, "train", train),
        generate("data_val", s.val_scenes, 2, "val", val),
        generate("data_train_shapes", s.train_scenes, 7, "train", shapes, "--random-shapes", "0.5"),
        generate("data_test", s.test_scenes, 3, "test", test),
        relnet("relnet_full", "the paper's six-way RelNet, random init (Table I, full model)", train, relnet_full,
               s.relnet_steps, s.relnet_warmup, "0.01", "--variant", "full"),
        relnet("relnet_graded", "graded outputs: how clearly each relation holds", train, relnet_graded,
               s.finetune_steps, s.finetune_warmup, "0.003", "--graded", "--init", str(relnet_full / "last.pt")),
        relnet("relnet_shapes_graded", "the graded teacher on random-shapes references", shapes, relnet_shapes,
               s.finetune_steps, s.finetune_warmup, "0.003", "--graded", "--init", str(relnet_graded / "last.pt"),
               "--channel-shuffle", "0.5"),
        cache("cache_graded_train", train, relnet_graded, work / "cache/graded_train", s.cache_images),
        cache("cache_graded_val", val, relnet_graded, work / "cache/graded_val", s.val_cache_images),
        spatial("spatial_graded", "Spatial-RelNet from the graded teacher (the paper's sampled loss)", train,
                "graded", spatial_graded, s.spatial_steps),
        cache("cache_shapes_train", shapes, relnet_shapes, work / "cache/shapes_train", s.shapes_cache_images),
        cache("cache_shapes_val", val, relnet_shapes, work / "cache/shapes_val", s.val_cache_images),
        spatial("spatial_shapes", "carried on to the random-shapes images and teacher", shapes, "shapes",
                spatial_shapes, s.shapes_spatial_steps, "--init", BestKept(spatial_graded)),
        Stage("export", "weights-only float16 file", ("export", "spatial", "--checkpoint", BestKept(spatial_shapes),
                                                      "--out-file", str(exported))),
        *(relnet(name, summary, shapes, out, s.imagenet_relnet_steps, s.imagenet_relnet_warmup, "0.01",
                 "--backbone", backbone, "--pretrained-lr-scale", "0.1", "--channel-shuffle", "0.25")
          for name, summary, out, backbone in (
              ("relnet_imagenet", "ResNet-18 + an ImageNet Lite0 stream", relnet_imagenet, "resnet18_lite0"),
              ("relnet_no_imagenet", "its control: the same schedule without the ImageNet stream", relnet_scratch,
               "resnet18"))),
        relnet("relnet_imagenet_more", "the ImageNet RelNet carried on for a second schedule",
               shapes, relnet_more, s.imagenet_more_steps, s.imagenet_relnet_warmup, "0.005",
               "--backbone", "resnet18_lite0", "--pretrained-lr-scale", "0.1", "--channel-shuffle", "0.25",
               "--init", str(relnet_imagenet / "last.pt")),
        *(relnet(name, f"{summary} schedule at {size}", shapes, out, steps, s.imagenet_relnet_warmup, lr,
                 "--backbone", "resnet18_lite0", "--size", size, "--pretrained-lr-scale", "0.1",
                 "--channel-shuffle", "0.25", "--init", str(source / "last.pt"))
          for name, summary, out, steps, lr, size, source in (
              ("relnet_imagenet_192", "a third", relnet_192, s.imagenet_192_steps, "0.003", "192x144", relnet_more),
              ("relnet_imagenet_256", "the shipped RelNet: a fourth", relnet_shipped, s.imagenet_256_steps, "0.002",
               "256x192", relnet_192))),
        Stage("export_relnet", "the shipped RelNet as a weights-only float16 file",
              ("export", "relnet", "--checkpoint", str(relnet_shipped / "last.pt"), "--out-file", str(exported_relnet))),
        Stage("eval_relnet", "Table I: the RelNets on the test split (unseen objects)",
              ("eval", "relnet", "--data", str(test), "--relnet-weights", *(str(run / "last.pt") for run in
                                                                        (relnet_full, relnet_graded, relnet_shapes,
                                                                         relnet_imagenet, relnet_scratch,
                                                                         relnet_more, relnet_192, relnet_shipped)),
               "--threads", t, "--quiet")),
        Stage("eval_spatial", "Table II: the result next to the shipped weights",
              ("eval", "spatial", "--data", str(test), "--spatial-weights", f"reproduced={exported}",
               "--spatial-weights", f"shipped={shipped}", "--no-oracle", "--markdown", str(work / "spatial_eval.md"),
               "--threads", t, "--quiet")),
    ]


def best_kept_checkpoint(run: Path) -> Path:
    """The kept `step_*.pt` of a Spatial-RelNet run with the lowest validation dense error (`metrics.jsonl`)."""
    errors: dict[int, float] = {}
    metrics = run / "metrics.jsonl"
    if metrics.exists():
        for line in metrics.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                errors[int(row["step"])] = float(row["val_dense_mse"])
    kept = {int(p.stem.split("_")[1]): p for p in run.glob("step_*.pt")}
    scored = [(errors[step], -step) for step in kept if step in errors]
    if not scored:
        raise UsageError(f"{run}: no kept checkpoint with a validation error (metrics.jsonl); train it with --val "
                         "and --val-cache, or rerun its stage")
    return kept[-min(scored)[1]]


class RecipeStageFailed(AssistantError):
    """A stage's command failed; its message already went to stderr, this one says how to go on."""

    def __init__(self, stage: Stage, exit_code: int, detail: str = "") -> None:
        self.exit_code = exit_code
        super().__init__(f"stage {stage.name} failed ({detail or f'exit {exit_code}'}): `{stage.shell()}`; fix that "
                         "and rerun the same `assistant reproduce weights` command to continue from this stage")


@dataclass(frozen=True)
class StageReport:
    """What `run_recipe` did with one stage: `skipped` (done before), `ran` or `resumed`, in seconds."""

    name: str
    status: str
    seconds: float


def run_recipe(stages: list[Stage], work: Path, invoke: Callable[[list[str]], int], until: str | None = None,
               log: Callable[[str], None] = print) -> list[StageReport]:
    """Run the stages not done yet, in order, through `invoke(argv) -> exit code`; stop after `until`."""
    names = [stage.name for stage in stages]
    if until is not None and until not in names:
        raise UsageError(f"--until {until}: no such stage; the stages are {', '.join(names)}")
    markers = work / ".recipe"
    markers.mkdir(parents=True, exist_ok=True)
    reports = []
    for i, stage in enumerate(stages, 1):
        marker = markers / f"{stage.name}.json"
        if marker.exists():
            done = json.loads(marker.read_text())
            if current_spelling(done.get("settings") or []) != stage.settings():
                raise UsageError(f"{work}: stage {stage.name} was done with other settings "
                                 f"(assistant {shlex.join(done['settings'])}); use another --work for these")
            reports.append(StageReport(stage.name, "skipped", 0.0))
            log(f"[{i}/{len(stages)}] {stage.name}: done before")
        else:
            argv = stage.argv()
            status = "resumed" if argv[-1] == "--resume" else "ran"
            log(f"[{i}/{len(stages)}] {stage.name}: {stage.summary}\n  $ {shlex.join(['assistant', *argv])}")
            start = time.monotonic()
            try:
                code = invoke(argv)
            except AssistantError as error:
                raise RecipeStageFailed(stage, error.exit_code, str(error)) from None
            if code != 0:
                raise RecipeStageFailed(stage, code)
            seconds = time.monotonic() - start
            _write_marker(marker, {"settings": stage.settings(), "argv": argv, "seconds": round(seconds, 1),
                                   "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
            reports.append(StageReport(stage.name, status, seconds))
        if stage.name == until:
            break
    return reports


def _write_marker(path: Path, payload: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, indent=1) + "\n")
    os.replace(tmp, path)
