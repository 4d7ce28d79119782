"""`assistant scene objects | show | relations`: the catalog and scenes, for people to look at."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from assistant.cli.output import print_json
from assistant.errors import UsageError
from assistant.outputs import check_output_file, make_parent_folder, write_image
from assistant.scene.catalog import CATALOG, GRAMMAR_OBJECTS
from assistant.cli.scene_views import all_relations, draw_boxes, labelled_view, scene_from_seed
from assistant.scene.scene_file import SceneSpec, load_scene, save_scene, settled_scene


def register(subparsers: argparse._SubParsersAction) -> None:
    scene = subparsers.add_parser("scene", help="inspect the object catalog and scenes")
    commands = scene.add_subparsers(dest="scene_command", metavar="COMMAND", required=True)

    objects = commands.add_parser("objects", help="list the object catalog with its properties")
    objects.add_argument("--json", action="store_true", help="one JSON object per line")
    objects.set_defaults(handler=_objects)

    show = commands.add_parser("show", help="render a scene with boxes and names to a PNG")
    source = show.add_mutually_exclusive_group(required=True)
    source.add_argument("--seed", type=int, help="a generated scene")
    source.add_argument("--scene", type=Path, help="a scene file (JSON; see docs in assistant/scene/scene_file.py)")
    show.add_argument("--out", type=Path, required=True, help="PNG to write")
    show.add_argument("--save-scene", type=Path, help="also write the (settled) scene file, to edit by hand")
    show.set_defaults(handler=_show)

    relations = commands.add_parser("relations", help="every pairwise relation the oracle finds in a scene")
    rsource = relations.add_mutually_exclusive_group(required=True)
    rsource.add_argument("--scene", type=Path, help="a scene file")
    rsource.add_argument("--seed", type=int, help="a generated scene")
    relations.add_argument("--all", action="store_true", help="also list pairs that form no relation")
    relations.add_argument("--json", action="store_true", help="one JSON object per pair")
    relations.set_defaults(handler=_relations)


def _objects(args: argparse.Namespace) -> int:
    for otype in CATALOG.values():
        row = {"name": otype.name, "size": list(otype.size), "container": otype.container, "support": otype.support,
               "graspable": otype.graspable, "nameable": otype.name in GRAMMAR_OBJECTS, "held_out": otype.held_out}
        if args.json:
            print_json(row)
        else:
            flags = [k for k in ("container", "support", "graspable", "held_out") if row[k]]
            size = " x ".join(f"{s * 100:.1f}" for s in otype.size)
            print(f"{otype.name:12s} {size:>20s} cm  {', '.join(flags)}")
    return 0


def _spec(args: argparse.Namespace) -> SceneSpec:
    if args.scene is not None:
        return load_scene(args.scene)
    if args.seed < 0:
        raise UsageError("--seed must be zero or positive")
    return scene_from_seed(args.seed)


def _show(args: argparse.Namespace) -> int:
    check_output_file(args.out, "--out", (".png",))
    if args.save_scene:
        check_output_file(args.save_scene, "--save-scene")
    spec = _spec(args)
    with spec.build() as world:
        view = labelled_view(world, spec)
        settled, notes = settled_scene(world, spec)
    image = draw_boxes(view.observation.rgb, view.boxes)
    make_parent_folder(args.out, "--out")
    write_image(args.out, image)
    if args.save_scene:
        make_parent_folder(args.save_scene, "--save-scene")
        save_scene(settled, args.save_scene)
        for note in notes:
            print(f"assistant: note: {note}", file=sys.stderr)
    print(f"wrote {args.out} ({', '.join(sorted(view.boxes))})")
    return 0


def _relations(args: argparse.Namespace) -> int:
    spec = _spec(args)
    with spec.build() as world:
        observation = world.render(spec.viewpoint)
        verdicts = all_relations(world, observation)
    for verdict in verdicts:
        if not verdict.holding and not args.all:
            continue
        if args.json:
            print_json(verdict.to_json())
        else:
            held = ", ".join(r.value for r in verdict.holding) or "-"
            best = max(verdict.scores.values())
            print(f"{verdict.subject:12s} {held:10s} {verdict.reference:12s} (score {best:.2f})")
    return 0
