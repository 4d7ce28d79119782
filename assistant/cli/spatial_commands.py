"""Spatial-RelNet commands: `train spatial`, `eval spatial`, `bench spatial`, `export spatial`.

    assistant cache teacher --data data/train --relnet-weights runs/relnet_full/last.pt --out cache/implant \
        --pairs-per-image 1 --limit 1500
    assistant train spatial --data data/train --cache cache/implant --val data/val --val-cache cache/val_implant \
        --out runs/spatial --steps 3000
    assistant eval spatial --data data/test --spatial-weights Ours=runs/spatial/last.pt --json --markdown table.md \
        --figure fig5.png
    assistant bench spatial --json
    assistant export spatial --checkpoint runs/spatial/last.pt      # -> the shipped weights
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from assistant.cli.config_options import add_config_arguments, config_from_args
from assistant.cli.groups import command_group, export_command, print_export
from assistant.cli.options import add_output_options, renamed
from assistant.cli.output import print_json
from assistant.errors import UsageError
from assistant.training.configs import SpatialTrainConfig


def _labelled(text: str) -> tuple[str, Path]:
    """`LABEL=PATH`, or a bare `PATH` (labelled by its folder's name, or its own when it has none)."""
    label, sep, path = text.partition("=")
    if not sep:
        bare = Path(text)
        return bare.parent.name or bare.stem, bare
    if not label or not path:
        raise argparse.ArgumentTypeError(f"{text!r}: expected [LABEL=]PATH, e.g. Ours=runs/spatial/last.pt")
    return label, Path(path)


TEACHER_FIELD_KINDS = ("implant", "replace", "max", "paste")
"""`eval spatial --teacher-field` kinds: the paper's summing implant, the replacing and the maximum one
(`hallucination.ImplantOp`), the paste baseline."""


def _teacher_field(text: str) -> tuple[str, Path]:
    kind, sep, path = text.partition(":")
    if not sep or kind not in TEACHER_FIELD_KINDS or not path:
        raise argparse.ArgumentTypeError(f"{text!r}: expected KIND:PATH with KIND one of {', '.join(TEACHER_FIELD_KINDS)}, "
                                         "e.g. implant:runs/relnet_graded/last.pt")
    return kind, Path(path)


def register(subparsers: argparse._SubParsersAction) -> None:
    train = command_group(subparsers, "train", help="train networks")
    t = train.add_parser("spatial", help="train Spatial-RelNet from a teacher cache (resumable)",
                         description="Train Spatial-RelNet with no pixel labels: the loss compares its maps with "
                         "the frozen RelNet's cached verdicts at pixels sampled from the maps (the paper), or at "
                         "every pixel (--loss dense).")
    add_config_arguments(t, SpatialTrainConfig)
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    t.add_argument("--stop-at", type=int, help="stop this invocation after step N")
    add_output_options(t)
    t.set_defaults(handler=_train)

    evaluate = command_group(subparsers, "eval", "evaluate networks and the whole pipeline")
    e = evaluate.add_parser("spatial", help="placement maps against the test split's annotators (Table II)",
                            description="Compare each method's maps with the synthetic annotators' distributions of "
                            "a test split: IoU at 0.25/0.5/0.75, mode and centroid distance, KL, JS, Kruskal-Wallis.")
    e.add_argument("--data", type=Path, required=True, help="test dataset folder (with ground truth)")
    renamed(e, "--checkpoint", e.add_argument(
        "--spatial-weights", type=_labelled, action="append", metavar="[LABEL=]FILE",
        help="Spatial-RelNet weights to evaluate, a training checkpoint or an exported file, named LABEL in the "
        "tables (repeatable; default: the shipped weights)"))
    e.add_argument("--no-uniform", action="store_true", help="leave out the uniform-map reference")
    e.add_argument("--no-oracle", action="store_true",
                   help="leave out the oracle region and the annotators sprayed again (the ceilings)")
    e.add_argument("--teacher-field", type=_teacher_field, action="append", metavar="KIND:PATH",
                   help="also score a RelNet teacher's own field (KIND: implant, replace, max or paste; PATH: a RelNet "
                   "checkpoint), as Spatial-RelNet would be taught; repeatable. On 2 CPU cores about 2 s per "
                   "reference and image for a 128 x 96 RelNet, 13 s for a 256 x 192 one: use --limit")
    e.add_argument("--limit", type=int, help="only the first N ground-truth images")
    e.add_argument("--seed", type=int, default=0, help="seed of the metric samples (default 0)")
    e.add_argument("--markdown", type=Path, help="write the tables (Markdown) to this file")
    e.add_argument("--figure", type=Path,
                   help="write a Fig. 5 style grid of the first checkpoint's maps (PNG; JPEG for a .jpg name)")
    e.add_argument("--figure-rows", type=int, default=6, help="scenes in the figure (default 6)")
    e.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    add_output_options(e, "print the results as JSON")
    e.set_defaults(handler=_eval)

    bench = command_group(subparsers, "bench", "measure speed and accuracy of a stage")
    b = bench.add_parser("spatial", help="Spatial-RelNet latency and throughput on CPU",
                         description="Time camera image + reference box -> six camera-resolution maps, by stage.")
    renamed(b, "--checkpoint", b.add_argument("--spatial-weights", type=Path, metavar="FILE",
                                              help="Spatial-RelNet weights to time (default: the shipped weights)"))
    b.add_argument("--repeats", type=int, default=50, help="timed runs (default 50)")
    b.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    add_output_options(b, "print the report as JSON")
    b.set_defaults(handler=_bench)

    export_command(subparsers, "spatial", "Spatial-RelNet", _export)


def _train(args: argparse.Namespace) -> int:
    from assistant.training.loop import is_main_process
    from assistant.training.spatial_training import train_spatial

    config = config_from_args(SpatialTrainConfig, args)
    result = train_spatial(config, resume=args.resume, progress=not args.quiet, stop_at=args.stop_at)
    report = {"checkpoint": result.checkpoint, "step": result.step, "seconds": round(result.seconds, 1),
              "images_per_second": round(result.images_per_second, 2), "last_loss": result.last_loss,
              "examples": result.examples, "val": result.metrics[-1] if result.metrics else None}
    if not is_main_process():  # under torchrun, the first process reports for all
        return 0
    if args.json:
        print_json(report)
    else:
        print(f"{result.checkpoint}: step {result.step}, {result.images_per_second:.1f} img/s, "
              f"last loss {result.last_loss:.4f}, {result.examples} examples")
    return 0


def _eval(args: argparse.Namespace) -> int:
    import torch

    from assistant.outputs import check_output_file

    if args.markdown:
        check_output_file(args.markdown, "--markdown")
    if args.figure:
        check_output_file(args.figure, "--figure")
    labels = [label for label, _ in args.spatial_weights or []]
    twice = sorted({label for label in labels if labels.count(label) > 1})
    if twice:
        raise UsageError(f"--spatial-weights: the label {', '.join(twice)} names more than one file, so their rows "
                         "would be pooled; name each, e.g. --spatial-weights last=runs/a/last.pt "
                         "--spatial-weights s500=runs/a/step_000500.pt")

    from assistant.dataset.format import Dataset
    from assistant.evaluation.spatial_eval import (ModelMaps, OracleGridMaps, OracleRegionMaps, ResprayMaps,
                                                   TeacherFieldMaps, UniformMaps, evaluate_spatial)
    from assistant.evaluation.spatial_metrics import comparison_markdown, table_markdown
    from assistant.models.checkpoint import load_relnet
    from assistant.models.hallucination import ImplantOp
    from assistant.models.spatial_weights import load_spatial_relnet

    torch.set_num_threads(max(1, args.threads))
    dataset = Dataset(args.data)
    sources, loaded = [], []
    for label, path in args.spatial_weights or [("Spatial-RelNet (shipped)", None)]:
        model, meta = load_spatial_relnet(path)
        sources.append(ModelMaps(label, model))
        loaded.append({"label": label, "path": meta["path"], "step": meta.get("step"),
                       "loss": (meta.get("train") or {}).get("loss"), "cache": (meta.get("train") or {}).get("cache")})
    for kind, path in args.teacher_field or []:
        relnet, meta = load_relnet(path)
        teacher, op = ("paste", ImplantOp.ADD) if kind == "paste" else \
            ("implant", ImplantOp.ADD if kind == "implant" else ImplantOp(kind))
        label = f"Teacher field: {kind}, {path.parent.name or path.name} step {meta.get('step')}"
        sources.append(TeacherFieldMaps(label, relnet, dataset, teacher, op))
        loaded.append({"label": label, "path": str(path), "step": meta.get("step"), "teacher": teacher,
                       "implant_op": op.value})
    if not args.no_uniform:
        sources.append(UniformMaps())
    if not args.no_oracle:
        sources.extend([OracleRegionMaps(), OracleGridMaps(), ResprayMaps()])
    t0 = time.perf_counter()
    evaluation = evaluate_spatial(dataset, sources, limit=args.limit, seed=args.seed, progress=not args.quiet)
    seconds = time.perf_counter() - t0
    comparison = comparison_markdown(evaluation.results)
    tables = table_markdown(evaluation.results)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(f"Placement maps on {args.data}: {evaluation.images} images, {evaluation.cases} "
                                 f"cases ({evaluation.skipped_empty} without annotations skipped).\n\n"
                                 f"{comparison}\n\n{tables}\n")
    if args.figure:
        _write_figure(args.figure, dataset, sources[0], args.figure_rows, args.limit)
    if args.json:
        print_json({"data": str(args.data), "images": evaluation.images, "cases": evaluation.cases,
                    "skipped_empty": evaluation.skipped_empty, "seconds": round(seconds, 1), "models": loaded,
                    "results": {name: agg.to_json() for name, agg in evaluation.results.items()},
                    "markdown": comparison})
    else:
        print(f"{evaluation.images} images, {evaluation.cases} cases ({evaluation.skipped_empty} empty skipped), "
              f"{seconds:.0f} s")
        print(comparison)
    return 0


def _write_figure(path: Path, dataset, source, rows: int, limit: int | None) -> None:
    from assistant.evaluation.figures import FigureRow, figure_grid
    from assistant.outputs import make_parent_folder, write_image

    ids = [r.image_id for r in dataset.records() if r.has_ground_truth][:limit]
    step = max(1, len(ids) // max(rows, 1))
    figure_rows = []
    for image_id in ids[::step][:rows]:
        record = dataset.record_by_id(image_id)
        _, reference, _ = record.primary
        rgb = dataset.rgb(image_id)
        maps = source.maps(rgb, record, reference, dataset.ground_truth(image_id))
        figure_rows.append(FigureRow(rgb, record.object(reference).box, maps, f"{image_id}: {reference}"))
    make_parent_folder(path, "--figure")
    write_image(path, figure_grid(figure_rows))


def _bench(args: argparse.Namespace) -> int:
    from assistant.models.spatial_bench import bench_spatial
    from assistant.models.spatial_weights import load_spatial_relnet

    if args.repeats <= 0:
        raise UsageError("--repeats must be positive")
    model, meta = load_spatial_relnet(args.spatial_weights)
    report = {"weights": meta["path"], **bench_spatial(model, repeats=args.repeats, threads=args.threads)}
    if args.json:
        print_json(report)
    else:
        for key, value in report.items():
            print(f"{key}: {value}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from assistant.models.spatial_weights import SHIPPED_WEIGHTS, export_spatial

    out = export_spatial(args.checkpoint, args.out_file or SHIPPED_WEIGHTS, half=not args.float32)
    print_export(args, out)
    return 0
