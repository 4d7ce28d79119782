"""RelNet commands: `train relnet`, `eval relnet`, `cache teacher`, `hallucinate`.

    assistant train relnet --variant full --data data/train --val data/val --out runs/relnet_full \
        --steps 12000 --batch 32 --threads 2            # progress bar; Ctrl-C, then --resume
    assistant eval relnet --data data/test --relnet-weights runs/relnet_full/last.pt runs/relnet_binary/last.pt --json
    assistant cache teacher --data data/train --relnet-weights runs/relnet_full/last.pt --out cache/teacher
    assistant hallucinate --data data/val --image 000003_1 --reference bowl --subject can --relation inside \
        --relnet-weights runs/relnet_full/last.pt --figure inside.png
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from assistant.cli.config_options import add_config_arguments, config_from_args
from assistant.cli.executor_options import add_executor_options, executor_from_args
from assistant.cli.groups import command_group, export_command, print_export
from assistant.cli.options import add_output_options, add_required_renamed, enum_values, lazy_choices, renamed
from assistant.cli.output import print_json
from assistant.errors import UsageError
from assistant.models.device import DEVICES, resolve_device
from assistant.relation import Relation
from assistant.training.configs import TrainConfig


BACKBONE_LABELS = {"resnet18_lite0": ", ImageNet stream", "efficientnet_lite0": ", Lite0 from ImageNet"}
"""What a Table I row adds to its variant's name for a RelNet with ImageNet weights (none: random init)."""


def _slice_size(text: str | None) -> tuple[int, int] | None:
    if not text:
        return None
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected HxW, e.g. 10x10") from None
    return h, w


def register(subparsers: argparse._SubParsersAction) -> None:
    train = command_group(subparsers, "train", help="train networks")
    t = train.add_parser("relnet", help="train the RelNet relation classifier (resumable)",
                         description="Train RelNet on the single-relation pairs of a dataset with class-balanced "
                         "batches, SGD and checkpoints every --checkpoint-every steps.")
    add_config_arguments(t, TrainConfig)
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    t.add_argument("--stop-at", type=int, help="stop this invocation after step N (the schedule keeps --steps)")
    add_output_options(t)
    t.set_defaults(handler=_train)

    evaluate = command_group(subparsers, "eval", "evaluate networks and the whole pipeline")
    e = evaluate.add_parser("relnet", help="per-relation accuracy of RelNet checkpoints (Table I layout)")
    e.add_argument("--data", type=Path, required=True, help="dataset folder (e.g. data/test)")
    renamed(e, "--checkpoint", e.add_argument(
        "--relnet-weights", type=Path, nargs="+", metavar="FILE",
        help="RelNet weights, one file per row (a training checkpoint or an exported file; default: the RelNet "
        "shipped in assistant/models/weights)"))
    e.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    e.add_argument("--device", choices=DEVICES, default="auto", help="auto (GPU when there is one), cpu or cuda")
    e.add_argument("--limit", type=int, help="evaluate only the first N pairs")
    e.add_argument("--by-reference", action="store_true",
                   help="also split the accuracy by the reference object's type (JSON: by_reference; text: the "
                   "groups below 90 %%)")
    add_output_options(e, "print JSON (one object, all weights)")
    e.set_defaults(handler=_eval)

    cache = subparsers.add_parser("cache", help="precomputed training signals").add_subparsers(
        dest="cache_command", metavar="WHAT", required=True)
    c = cache.add_parser("teacher", help="RelNet's hallucination posteriors at every grid cell (resumable)")
    c.add_argument("--data", type=Path, required=True, help="dataset folder")
    renamed(c, "--checkpoint", c.add_argument(
        "--relnet-weights", type=Path, metavar="FILE",
        help="the frozen RelNet teacher's weights (default: the shipped RelNet; not for the oracle teachers)"))
    c.add_argument("--out", type=Path, required=True, help="cache folder")
    teacher = c.add_argument("--teacher", default="implant",
                   help="implant the subject's RelNet features (the paper's method, default), paste its pixels "
                   "into the RGB image (the paper's baseline), or oracle: the relation oracle's clarity on the same "
                   "grid, what a perfect RelNet would say (a diagnostic upper bound; it uses the 3-D scene); oracle_anywhere: "
                   "the same at every pixel, not only on the free surface it sees")
    lazy_choices(teacher, "assistant.training.teacher_cache", "TEACHERS")
    _add_hallucination_options(c)
    c.add_argument("--pairs-per-image", type=int, help="cache at most N (reference, subject) pairs per image")
    renamed(c, "--max-images", c.add_argument("--limit", type=int, metavar="N", help="only the first N images"))
    c.add_argument("--dtype", choices=("float16", "float32"), default="float16", help="stored precision")
    c.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    c.add_argument("--benchmark", type=int, metavar="N", help="afterwards, time N cached pairs against "
                   "hallucinating 120 sampled cells of each on the fly")
    add_executor_options(c, "image")
    add_output_options(c, "print the report as JSON")
    c.set_defaults(handler=_cache)

    export_command(subparsers, "relnet", "RelNet", _export)

    h = subparsers.add_parser("hallucinate", help="image of RelNet's posterior over every implant position",
                              description="Implant the subject's features (or, with --teacher paste, paste its "
                              "pixels) at every stride-8 grid cell and draw RelNet's posterior for one relation over "
                              "the image.")
    h.add_argument("--data", type=Path, required=True, help="dataset folder")
    h.add_argument("--image", required=True, help="image id, e.g. 000003_1")
    h.add_argument("--reference", required=True, help="reference object name")
    h.add_argument("--subject", required=True, help="subject object name")
    h.add_argument("--relation", required=True, help="relation id: " + ", ".join(r.value for r in Relation))
    renamed(h, "--checkpoint", h.add_argument("--relnet-weights", type=Path, metavar="FILE",
                                              help="RelNet weights (default: the shipped RelNet)"))
    add_required_renamed(h, "--out", "--figure", type=Path, metavar="FILE", help="PNG to write")
    lazy_choices(h.add_argument("--teacher", default="implant",
                                help="implant features (default) or paste pixels (the paper's baseline)"),
                 "assistant.training.teacher_cache", "RELNET_TEACHERS")
    _add_hallucination_options(h)
    h.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    add_output_options(h, "print a JSON summary")
    h.set_defaults(handler=_hallucinate)


def _add_hallucination_options(parser: argparse.ArgumentParser) -> None:
    """--mask-mode, --slice-size and --implant: how the subject is hallucinated (cache teacher and hallucinate)."""
    lazy_choices(parser.add_argument("--mask-mode", default="follow",
                                     help="what the subject mask shows while hallucinating (default follow; implant "
                                     "only)"), "assistant.models.hallucination", "MaskMode", enum_values)
    parser.add_argument("--slice-size", type=_slice_size, help="resample subject slices to HxW cells (paper: 10x10)")
    lazy_choices(parser.add_argument("--implant", default="add",
                                     help="add the subject's slice to the scene's features (the paper, default), "
                                     "replace the cells it covers (what pasted pixels do to the image) or take the "
                                     "maximum (ablations); implant only"),
                 "assistant.models.hallucination", "ImplantOp", enum_values)


def _train(args: argparse.Namespace) -> int:
    from assistant.training.loop import is_main_process
    from assistant.training.relnet_training import train_relnet

    config = config_from_args(TrainConfig, args)
    result = train_relnet(config, resume=args.resume, progress=not args.quiet, stop_at=args.stop_at)
    report = {"checkpoint": result.checkpoint, "step": result.step, "seconds": round(result.seconds, 1),
              "images_per_second": round(result.images_per_second, 2), "last_loss": result.last_loss,
              "train_pairs": result.class_counts, "val": result.metrics[-1] if result.metrics else None}
    if not is_main_process():  # under torchrun, the first process reports for all
        return 0
    if args.json:
        print_json(report)
    else:
        print(f"{result.checkpoint}: step {result.step}, {result.images_per_second:.1f} img/s, "
              f"last loss {result.last_loss:.3f}; training pairs " + ", ".join(f"{k} {v}" for k, v in result.class_counts.items()))
        if result.metrics:
            print(f"validation mean accuracy {100 * result.metrics[-1]['mean']:.1f} %")
    return 0


def _eval(args: argparse.Namespace) -> int:
    import torch

    from assistant.dataset.format import Dataset
    from assistant.models.checkpoint import load_relnet
    from assistant.training.pairs import PairDataset
    from assistant.training.relnet_eval import evaluate, table_markdown, weakest_groups

    torch.set_num_threads(max(1, args.threads))
    device = resolve_device(args.device)
    dataset = Dataset(args.data)
    rows, results, cached = [], [], {}
    checkpoints = []
    for path in args.relnet_weights or [None]:  # None: the shipped RelNet
        model, meta = load_relnet(path)
        path = Path(meta["path"])
        checkpoints.append(path)
        model.to(device)
        key = (model.config.variant, model.config.width, model.config.height, model.config.learns_unrelated)
        if key not in cached:
            cached[key] = PairDataset(dataset, model.config)
        t0 = time.perf_counter()
        s = evaluate(model, cached[key], limit=args.limit, progress=not args.quiet, per_reference=args.by_reference)
        label = model.config.spec.label + (" + no-relation class" if model.config.none_class else "") \
            + (", graded" if model.config.graded else "") + BACKBONE_LABELS.get(model.config.backbone, "")
        rows.append((label, s))
        results.append({"checkpoint": str(path), "variant": model.config.variant, "label": label,
                        "step": meta.get("step"), "seconds": round(time.perf_counter() - t0, 1), **s.to_json()})
    labels = [label for label, _ in rows]
    rows = [(f"{label} ({Path(path).parent.name or path})" if labels.count(label) > 1 else label, s)
            for (label, s), path in zip(rows, checkpoints)]  # two graded full models: say which run is which
    for (label, _), result in zip(rows, results):
        result["label"] = label
    table = table_markdown(rows)
    if args.json:
        print_json({"data": str(args.data), "results": results, "markdown": table})
    else:
        print(f"RelNet on {args.data} ({sum(rows[0][1].counts.values())} pairs), accuracy in %:")
        print(table)
        for (label, s), result in zip(rows, results):
            if s.by_reference is not None:
                weak = weakest_groups(s.by_reference)
                print(f"{label} ({result['checkpoint']}), by reference: "
                      + ("every group at 90 % or more" if not weak else f"{len(weak)} groups below 90 %"))
                print("\n".join(weak))
    return 0


def _cache(args: argparse.Namespace) -> int:
    from assistant.models.hallucination import ImplantOp, MaskMode
    from assistant.training.teacher_cache import RELNET_TEACHERS, CacheRequest, benchmark_cache, build_teacher_cache

    if args.relnet_weights is not None and args.teacher not in RELNET_TEACHERS:
        raise UsageError(f"--teacher {args.teacher} asks no RelNet; leave out --relnet-weights")
    if args.benchmark and args.teacher not in RELNET_TEACHERS:
        raise UsageError(f"--benchmark times a RelNet teacher against its cache; the {args.teacher} teacher asks "
                         "no RelNet")
    request = CacheRequest(data=args.data, checkpoint=args.relnet_weights, out=args.out, mask_mode=MaskMode(args.mask_mode),
                           slice_size=args.slice_size, pairs_per_image=args.pairs_per_image,
                           max_images=args.limit, dtype=args.dtype, threads=args.threads, teacher=args.teacher,
                           implant_op=ImplantOp(args.implant))
    with executor_from_args(args) as executor:  # before anything is written: a missing Ray is exit 6
        report = build_teacher_cache(request, progress=not args.quiet, executor=executor)
    if args.benchmark:
        report["benchmark"] = benchmark_cache(request, examples=args.benchmark)
    if args.json:
        print_json(report)
    else:
        print(f"{report['out']}: {report['images_made']} images made ({report['pairs_made']} pairs, "
              f"{report['seconds_per_pair']} s/pair), {report['images_resumed']} already there")
        if args.benchmark:
            b = report["benchmark"]
            print(f"per sampled location: on the fly {b['on_the_fly_ms_per_location']} ms, cached "
                  f"{b['cached_ms_per_location']} ms ({b['speedup']}x faster), max difference {b['max_abs_difference']:.2e}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from assistant.models.checkpoint import SHIPPED_RELNET, export_weights, load_relnet

    out = args.out_file or SHIPPED_RELNET
    export_weights(args.checkpoint, out, half=not args.float32)
    load_relnet(out)  # the written file must load as what it claims to be
    print_export(args, out)
    return 0


def _hallucinate(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np
    import torch

    from assistant.dataset.format import Dataset
    from assistant.models.checkpoint import load_relnet
    from assistant.models.hallucination import ImplantOp, MaskMode
    from assistant.training.teacher_cache import check_teacher, pair_teacher

    try:
        relation = Relation.parse(args.relation)
    except ValueError as error:
        raise UsageError(str(error)) from None
    torch.set_num_threads(max(1, args.threads))
    dataset = Dataset(args.data)
    if args.image not in dataset.image_ids:
        raise UsageError(f"image {args.image!r} is not in {args.data} (ids look like {dataset.image_ids[0]})"
                         if dataset.image_ids else f"{args.data} holds no images")
    record = dataset.record_by_id(args.image)
    boxes = {o.name: o.box for o in record.objects}
    for role, name in (("reference", args.reference), ("subject", args.subject)):
        if name not in boxes:
            raise UsageError(f"--{role} {name!r} is not visible in image {args.image}; visible: {', '.join(boxes)}")
    if args.reference == args.subject:
        raise UsageError("--reference and --subject must be different objects")
    check_teacher(args.teacher, MaskMode(args.mask_mode), args.slice_size, ImplantOp(args.implant))
    model, _ = load_relnet(args.relnet_weights)
    rgb_full = dataset.rgb(args.image)
    t0 = time.perf_counter()
    field = pair_teacher(model, dataset, record, args.reference, args.subject, args.teacher, MaskMode(args.mask_mode),
                         args.slice_size, implant_op=ImplantOp(args.implant)).field().numpy()
    seconds = time.perf_counter() - t0
    channel = field[relation.channel]
    height, width = rgb_full.shape[:2]
    # Nearest upsampling shows the grid cells honestly; each cell covers 8 input pixels.
    heat = cv2.resize(channel, (width, height), interpolation=cv2.INTER_NEAREST)
    colour = cv2.applyColorMap((np.clip(heat, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_JET)
    bgr = cv2.cvtColor(rgb_full, cv2.COLOR_RGB2BGR)
    overlay = cv2.addWeighted(bgr, 0.5, colour, 0.5, 0)
    for name, box, tint in ((args.reference, boxes[args.reference], (255, 255, 255)),
                            (args.subject, boxes[args.subject], (0, 0, 0))):
        cv2.rectangle(overlay, (box.u0, box.v0), (box.u1 - 1, box.v1 - 1), tint, 1)
        cv2.putText(overlay, name, (box.u0, max(box.v0 - 3, 9)), cv2.FONT_HERSHEY_SIMPLEX, 0.35, tint, 1, cv2.LINE_AA)
    cv2.putText(overlay, f"P({relation.value}) max {channel.max():.2f}", (4, height - 6), cv2.FONT_HERSHEY_SIMPLEX,
                0.4, (255, 255, 255), 1, cv2.LINE_AA)
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.figure), overlay):
        raise UsageError(f"could not write {args.figure}; check the folder and the .png suffix")
    summary = {"figure": str(args.figure), "teacher": args.teacher, "relation": relation.value,
               "max": float(channel.max()),
               "mean": float(channel.mean()), "argmax_cell": [int(i) for i in np.unravel_index(channel.argmax(), channel.shape)[::-1]],
               "grid": list(channel.shape), "seconds": round(seconds, 2)}
    if args.json:
        print_json(summary)
    else:
        print(f"{args.figure}: P({relation.value}) over {channel.shape[1]}x{channel.shape[0]} cells, max {summary['max']:.2f} "
              f"at cell {summary['argmax_cell']}, computed in {seconds:.1f} s")
    return 0
