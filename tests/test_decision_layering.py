"""Decision code reads the scene from its sensors, never from the simulator's geometry.

The packages that decide (perception, language, models, placement, and the planning side of
motion) may not import `World`, call the world's geometry (`geometry`, `geometries`,
`surface_height`, `overlapping`, `pose`, `yaw`) or read a world's `objects`, `table` or `floor`.
The exceptions are named below, each with its reason: the oracle modes (upper bounds chosen by
a flag) and the robot's knowledge of itself and of what it holds. The oracle knowledge adapter
itself lives in `assistant/pipeline/scene_knowledge.py`, above these packages.
"""

from __future__ import annotations

import ast
from pathlib import Path

import assistant

ROOT = Path(assistant.__file__).parent
DECISION_PACKAGES = ("perception", "language", "models", "placement")
DECISION_MOTION_MODULES = ("planning.py", "planning_scene.py", "ik.py", "reach.py", "place.py", "grasp.py")
"""The planning side of motion (execution, the simulated robot and the benchmarks move the real arm)."""

GEOMETRY_CALLS = {"geometry", "geometries", "surface_height", "overlapping", "pose", "yaw"}
WORLD_FIELDS = {"objects", "table", "floor"}

ALLOWED = {
    ("placement/heatmaps.py", "OracleHeatmaps"): "--heatmaps oracle: the relation oracle's map, an upper bound",
    ("motion/planning.py", "world_obstacles"): "--scene-knowledge oracle: the exact bodies as obstacles",
    ("motion/planning.py", "first_collision"): "names what a collision met, for the failure message, in the collision "
    "robot's own world (the planning scene's; the exact bodies only under --scene-knowledge oracle)",
    ("motion/planning_scene.py", "PlanningScene"): "its `world` is its own collision world, built from perception",
    ("motion/place.py", "place_tcp_position"): "the held object's size: the robot knows what it was handed",
    ("motion/place.py", "candidate_yaws"): "the held object's shape: the robot knows what it was handed",
    ("motion/place.py", "way_home_after"): "the held object's size, to probe the way home past it",
    ("motion/place.py", "place"): "after the place: where the object came to rest (the measured error)",
    ("motion/place.py", "hand_opens_free"): "the collision robot's own table and floor (the planning scene's, built "
    "from perception; the exact ones only under --scene-knowledge oracle), left to the pick's own table margin",
}
IMPORTS_ALLOWED = {
    "placement/heatmaps.py": "OracleHeatmaps (--heatmaps oracle) is given the World",
    "motion/place.py": "`place` moves the arm in the physics world; its decisions use the planning scene",
}


def decision_modules() -> list[Path]:
    files = [f for package in DECISION_PACKAGES for f in sorted((ROOT / package).rglob("*.py"))]
    return files + [ROOT / "motion" / name for name in DECISION_MOTION_MODULES]


def _is_world(node: ast.AST) -> bool:
    """`world`, `self.world`, `robot.world`, `...world`: an expression that names a world."""
    if isinstance(node, ast.Name):
        return node.id == "world"
    return isinstance(node, ast.Attribute) and node.attr == "world"


def violations(path: Path, relative: str | None = None) -> list[str]:
    """Every forbidden use in one file, as "file:line what (in function)", allow-listed ones left out."""
    tree = ast.parse(path.read_text())
    relative = relative or path.relative_to(ROOT).as_posix()
    found: list[str] = []

    def visit(node: ast.AST, scope: tuple[str, ...]) -> None:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            scope = scope + (node.name,)
        if any((relative, name) in ALLOWED for name in scope):
            return
        what = None
        if isinstance(node, ast.ImportFrom) and node.module == "assistant.scene.world":
            if any(alias.name == "World" for alias in node.names) and relative not in IMPORTS_ALLOWED:
                what = "imports World"
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in GEOMETRY_CALLS:
            if _is_world(node.func.value):
                what = f"calls world.{node.func.attr}()"
        elif isinstance(node, ast.Attribute) and node.attr in WORLD_FIELDS and _is_world(node.value):
            what = f"reads world.{node.attr}"
        if what:
            found.append(f"{relative}:{node.lineno} {what} (in {'.'.join(scope) or 'module'})")
        for child in ast.iter_child_nodes(node):
            visit(child, scope)

    visit(tree, ())
    return found


def test_decision_code_never_reads_the_simulators_geometry():
    """No decision module imports World or reads its geometry outside the named exceptions."""
    found = [v for path in decision_modules() for v in violations(path)]
    assert not found, "decision code reads World geometry:\n" + "\n".join(found)


def test_the_check_sees_what_it_forbids(tmp_path):
    """The checker flags an import of World, a geometry call and a read of world.objects (it is not vacuous)."""
    sample = tmp_path / "probe.py"
    sample.write_text("from assistant.scene.world import World\n"
                      "def decide(world, robot):\n"
                      "    return world.geometry('box'), robot.world.objects, world.table\n")
    found = violations(sample, "placement/probe.py")
    assert len(found) == 4, found


def test_every_allowed_exception_still_exists():
    """Each allow-list entry names a function or class that is there (a stale exception would hide nothing)."""
    for (relative, name), reason in ALLOWED.items():
        tree = ast.parse((ROOT / relative).read_text())
        names = {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
        assert name in names, f"{relative}: {name} ({reason}) is gone; remove it from ALLOWED"
