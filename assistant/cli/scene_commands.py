"""`assistant scene objects | show | relations`: the catalog and scenes, for people to look at.

    assistant scene objects --json
    assistant scene show --scene-seed 7 --figure scene.png --save-scene scene.json
    assistant scene relations --scene scene.json --json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from assistant.cli.options import add_output_options, add_required_renamed, renamed
from assistant.cli.output import print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    scene = subparsers.add_parser("scene", help="inspect the object catalog and scenes")
    commands = scene.add_subparsers(dest="scene_command", metavar="COMMAND", required=True)

    objects = commands.add_parser("objects", help="list the object catalog with its properties")
    add_output_options(objects, "one JSON object per line")
    objects.set_defaults(handler=_objects)

    show = commands.add_parser("show", help="render a scene with boxes and names to a PNG")
    source = show.add_mutually_exclusive_group(required=True)
    add_scene_seed_option(source)
    source.add_argument("--scene", type=Path, help="a scene file (JSON; docs/scene_files.md)")
    add_required_renamed(show, "--out", "--figure", type=Path, metavar="FILE", help="PNG to write")
    show.add_argument("--save-scene", type=Path, help="also write the (settled) scene file, to edit by hand")
    show.add_argument("--text", metavar="TEXT",
                      help="an instruction, e.g. \"put the ball left of the mug\": draw only the objects its words "
                      "may mean, numbered in the order the clarification question names them (resolved from the "
                      "camera, as `assistant run` does), and print the question or the object chosen")
    add_output_options(show, "print what was written as JSON")
    show.set_defaults(handler=_show)

    relations = commands.add_parser("relations", help="every pairwise relation the oracle finds in a scene")
    rsource = relations.add_mutually_exclusive_group(required=True)
    rsource.add_argument("--scene", type=Path, help="a scene file")
    add_scene_seed_option(rsource)
    relations.add_argument("--all", action="store_true", help="also list pairs that form no relation")
    add_output_options(relations, "one JSON object per pair")
    relations.set_defaults(handler=_relations)


def add_scene_seed_option(group: argparse._ActionsContainer) -> None:
    """`--scene-seed N`: the generated scene N (`--seed`, the old name, still works here)."""
    renamed(group, "--seed", group.add_argument("--scene-seed", type=int, metavar="N",
                                                help="a generated scene (its primary relation cycles with N)"))


def _objects(args: argparse.Namespace) -> int:
    from assistant.scene.catalog import CATALOG, GRAMMAR_OBJECTS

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


def _spec(args: argparse.Namespace):
    from assistant.scene.generator import scene_from_seed
    from assistant.scene.scene_file import load_scene

    if args.scene is not None:
        return load_scene(args.scene)
    return scene_from_seed(args.scene_seed)  # main() refused a negative seed


def _show(args: argparse.Namespace) -> int:
    from assistant.cli.scene_views import draw_boxes, labelled_view, resolved_view
    from assistant.outputs import check_output_file, make_parent_folder, write_image
    from assistant.scene.scene_file import save_scene, settled_scene

    check_output_file(args.figure, "--figure", (".png",))
    if args.save_scene:
        check_output_file(args.save_scene, "--save-scene")
    instruction = None
    if args.text is not None:
        from assistant.language import Parser, load_vocabulary

        instruction = Parser(load_vocabulary()).parse(args.text)  # before the scene is built: a typo costs nothing
    spec = _spec(args)
    resolved = None
    with spec.build() as world:
        view = labelled_view(world, spec)
        settled, notes = settled_scene(world, spec)
        if instruction is not None:
            resolved = resolved_view(world, view.observation, instruction)
    if resolved is None:
        image = draw_boxes(view.observation.rgb, view.boxes)
    else:
        image = draw_boxes(view.observation.rgb, {str(i + 1): view.boxes[name] for i, name in
                                                  enumerate(resolved.candidates) if name in view.boxes},
                           caption=resolved.said)
    make_parent_folder(args.figure, "--figure")
    write_image(args.figure, image)
    if args.save_scene:
        make_parent_folder(args.save_scene, "--save-scene")
        save_scene(settled, args.save_scene)
        for note in notes:
            print(f"assistant: note: {note}", file=sys.stderr)
    if args.json:
        report = {"figure": str(args.figure), "scene_file": str(args.save_scene) if args.save_scene else None,
                  "objects": sorted(view.boxes), "notes": notes if args.save_scene else []}
        if resolved is not None:
            report["referring"] = resolved.to_json()
        print_json(report)
    else:
        if resolved is not None:
            print(resolved.said)
            for i, (name, label) in enumerate(zip(resolved.candidates, resolved.labels)):
                print(f"  {i + 1}. {label} ({name})")
        print(f"wrote {args.figure} ({', '.join(sorted(view.boxes))})")
    return 0


def _relations(args: argparse.Namespace) -> int:
    from assistant.cli.scene_views import all_relations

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
