"""Scene files: a JSON description of a tabletop a person can write by hand.

Format (version "assistant-scene/1"):

```json
{
  "format": "assistant-scene/1",
  "objects": [
    {"name": "book", "position": [0.50, 0.10], "yaw": 0.3},
    {"name": "duck", "position": [0.50, 0.10], "color": [1.0, 0.8, 0.1]},
    {"name": "bowl", "position": [0.45, -0.15]}
  ],
  "viewpoint": "oblique",
  "tablecloth": "oak",
  "held": "mug"
}
```

* `objects`: catalog names (`assistant scene objects` lists them); a type may appear several times
  (two mugs), each instance then known by its `id` (lower case, e.g. "red_mug"; left out, the
  instances of a repeated type are numbered "mug_1", "mug_2" in file order; a type that appears
  once is known by its name). Instructions tell them apart by colour, size and place, seen by the
  camera (`assistant.perception.referents`), never by these fields. `position`
  is (x, y) in metres on the table (the camera looks along +x from near x = 0; the workspace
  is x 0.30..0.70, y -0.28..0.28). Each object's footprint must lie 1 cm inside the table top
  (or the file is refused); where a robot works (run, study), also in front of the robot's strip at
  the far edge (`assistant.scene.world.ROBOT_ZONE`: x < 0.86 for objects up to 15 cm tall).
  Objects are set down in file order on whatever is below them,
  so the duck above lands on the book. Optional: `yaw` (radians), `color` (RGB or RGBA in 0..1),
  `z` (height of the object's bottom, metres, to override the automatic stacking), `scale`
  ([sx, sy, sz] factors in 0.1..10 on the catalog size, each side then 0.5..45 cm; the dataset
  generator's size jitter and random shapes write it).
* `viewpoint`: one of the named viewpoints (oblique, high, top_down) or an object with
  target/distance/azimuth/elevation[/fov].
* `tablecloth`: a name from `assistant.scene.surfaces.TABLECLOTHS` (default "white").
* `lighting`: optional object (direction, color, ambient, diffuse, specular, shadow).
* `held`: optional catalog name of a graspable object in the robot's gripper (not on the table).
* `floor`: optional RGB colour of the floor around the table.
* `primary`, `attempts`: informational, written by the dataset generator (the pair the scene was
  built around, and how many draws it took); ignored when reading.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from assistant.errors import SceneFileError, UnknownObjectError
from assistant.scene.camera import CameraSettings, Viewpoint, named_viewpoints
from assistant.scene.catalog import CATALOG, RGBA
from assistant.scene.surfaces import TABLECLOTHS, Lighting
from assistant.scene.world import (DEFAULT_FLOOR, TABLE_EDGE_MARGIN, TABLE_HEIGHT, TABLE_TOP_CENTER,
                                   TABLE_TOP_SIZE, World, robot_zone_x)

SCENE_FORMAT = "assistant-scene/1"
MIN_SCALE, MAX_SCALE = 0.1, 10.0
"""Allowed per-axis size factors of an object instance (the dataset's random shapes reach 0.12 and 8)."""
VIEWPOINT_RANGES = {"distance": (0.2, 5.0, "metres from the target"), "azimuth": (-360.0, 360.0, "degrees"),
                    "elevation": (5.0, 90.0, "degrees above the table"), "fov": (10.0, 120.0, "degrees")}
"""What a custom viewpoint may ask for: a camera that looks down at the table from where it can see it."""
LIGHT_RANGE = (0.0, 2.0)
"""Range of the lighting's colour factors and its ambient, diffuse and specular coefficients."""
MAX_YAW = 4 * math.pi
"""Largest |yaw| (radians) an object may be given."""
MAX_Z_ABOVE_TABLE = 1.0
"""Highest bottom (metres above the table top) an object's `z` may give."""
ROUND_SHAPES = frozenset({"cylinder", "sphere", "round_container", "bottle"})
"""Shapes whose footprint is a disc: their yaw does not change how far they reach."""
OBJECT_ID = re.compile(r"[a-z][a-z0-9_]{0,31}")
"""What an object's `id` may be: short, lower case, safe in file names and on a command line."""
MIN_EXTENT, MAX_EXTENT = 0.005, 0.45
"""Allowed extent (metres) of a scaled object along each axis: from a thin slab to the workspace's width."""


@dataclass(frozen=True)
class PlacedObject:
    """One object of a scene: where it is put down, before physics settles it."""

    name: str
    position: tuple[float, float]
    yaw: float = 0.0
    color: RGBA | None = None
    z: float | None = None
    scale: tuple[float, float, float] | None = None
    """Per-axis factors on the catalog size (an instance of another size); None is the catalog size."""
    id: str | None = None
    """The instance's id in the scene (several mugs: "mug_1", "red_mug"); None: the type's name is its id."""

    @property
    def key(self) -> str:
        """The id the world, the detector and every record know this object by."""
        return self.id or self.name

    def to_json(self) -> dict:
        data: dict[str, Any] = {"name": self.name, "position": [round(self.position[0], 5), round(self.position[1], 5)],
                                "yaw": round(self.yaw, 5)}
        if self.id is not None:
            data["id"] = self.id
        if self.color is not None:
            data["color"] = [round(c, 4) for c in self.color]
        if self.z is not None:
            data["z"] = round(self.z, 5)
        if self.scale is not None:
            data["scale"] = [round(f, 4) for f in self.scale]
        return data


@dataclass(frozen=True)
class SceneSpec:
    """A whole scene: objects, camera viewpoint, table surface, light, and the held object."""

    objects: tuple[PlacedObject, ...]
    viewpoint: Viewpoint
    tablecloth: str = "white"
    lighting: Lighting = field(default_factory=Lighting)
    held: str | None = None
    floor: RGBA = DEFAULT_FLOOR
    """Colour of the floor around the table (the "room")."""

    def to_json(self) -> dict:
        data: dict[str, Any] = {
            "format": SCENE_FORMAT,
            "objects": [o.to_json() for o in self.objects],
            "viewpoint": self.viewpoint.to_json(),
            "tablecloth": self.tablecloth,
            "lighting": self.lighting.to_json(),
            "floor": [round(c, 4) for c in self.floor],
        }
        if self.held is not None:
            data["held"] = self.held
        return data

    def build(self, camera: CameraSettings | None = None, settle: bool = True, gui: bool = False) -> World:
        """A world holding this scene, settled under physics. The caller closes it."""
        world = World(tablecloth=TABLECLOTHS[self.tablecloth], lighting=self.lighting, camera=camera,
                      floor_color=self.floor, gui=gui)
        try:
            for obj in self.objects:
                world.add_object(obj.name, obj.position, obj.yaw, color=obj.color, bottom_z=obj.z, scale=obj.scale,
                                 object_id=obj.key)
            if settle:
                world.settle()
        except BaseException:
            world.close()
            raise
        return world


def scene_to_text(spec: SceneSpec) -> str:
    """The scene as JSON with one line per object, easy to read and edit by hand."""
    data = spec.to_json()
    lines = ["{"]
    items = list(data.items())
    for i, (key, value) in enumerate(items):
        comma = "," if i < len(items) - 1 else ""
        if key == "objects":
            rows = ",\n".join(f"    {json.dumps(obj)}" for obj in value)
            lines.append(f'  "objects": [\n{rows}\n  ]{comma}')
        else:
            lines.append(f"  {json.dumps(key)}: {json.dumps(value)}{comma}")
    lines.append("}")
    return "\n".join(lines) + "\n"


def settled_scene(world: World, spec: SceneSpec) -> tuple[SceneSpec, list[str]]:
    """`spec` as physics left it in `world`: each object at its settled x, y and yaw (and, where the file gave
    a `z`, its settled bottom height). An object that fell off the table is left out, and named in the notes
    returned with the scene, rather than saved at a height it no longer has."""
    objects, notes = [], []
    (x_lo, x_hi), (y_lo, y_hi) = _table_bounds()
    for obj in spec.objects:
        position, _ = world.pose(obj.key)
        bottom = world.geometry(obj.key).z_min
        x, y = float(position[0]), float(position[1])
        if bottom < TABLE_HEIGHT - 0.05 or not (x_lo <= x <= x_hi and y_lo <= y <= y_hi):
            notes.append(f"the {obj.key} fell off the table while the scene settled; it is left out of the saved scene")
            continue
        objects.append(replace(obj, position=(x, y), yaw=world.yaw(obj.key),
                               z=max(bottom, TABLE_HEIGHT) if obj.z is not None else None))
    return replace(spec, objects=tuple(objects)), notes


def save_scene(spec: SceneSpec, path: Path) -> None:
    """Write `scene_to_text(spec)` to `path`; a path that cannot be written is a SceneFileError naming it."""
    try:
        Path(path).write_text(scene_to_text(spec))
    except OSError as error:
        raise SceneFileError(f"could not write the scene file {path} ({error.strerror}); choose a folder you can "
                             "write to") from None


def load_scene(path: Path) -> SceneSpec:
    """Read and validate a scene file; every problem names the file and the field."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SceneFileError(f"scene file {str(path)!r} does not exist") from None
    except UnicodeDecodeError:
        raise SceneFileError(f"{path}: not a text file; a scene file is JSON (see `assistant scene show --help`)") from None
    except OSError as error:
        raise SceneFileError(f"cannot read scene file {str(path)!r}: {error.strerror}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise SceneFileError(f"{path}: not valid JSON (line {error.lineno}, column {error.colno}: {error.msg})") from None
    except RecursionError:
        raise SceneFileError(f"{path}: the JSON is nested too deeply to be a scene file; see the format in "
                             "`assistant scene show --help`") from None
    return parse_scene(data, where=str(path))


def parse_scene(data: Any, where: str = "scene") -> SceneSpec:
    """Validate a decoded scene document (see the module docstring for the format)."""
    if not isinstance(data, dict):
        raise SceneFileError(f"{where}: the scene must be a JSON object with an 'objects' list")
    version = data.get("format", SCENE_FORMAT)
    if version != SCENE_FORMAT:
        raise SceneFileError(f"{where}: field 'format' is {version!r}; this version reads {SCENE_FORMAT!r}")
    unknown_fields = set(data) - {"format", "objects", "viewpoint", "tablecloth", "lighting", "held", "floor",
                                  "primary", "attempts"}
    if unknown_fields:
        raise SceneFileError(f"{where}: unknown field(s) {', '.join(sorted(unknown_fields))}; "
                             "allowed: format, objects, viewpoint, tablecloth, lighting, held, floor (and the generator's "
                             "primary, attempts)")
    raw_objects = data.get("objects")
    if not isinstance(raw_objects, list) or not raw_objects:
        raise SceneFileError(f"{where}: field 'objects' must be a non-empty list of objects")
    objects = _with_ids(tuple(_parse_object(item, f"{where}: objects[{i}]") for i, item in enumerate(raw_objects)),
                        where)
    names = [o.name for o in objects]
    viewpoint = _parse_viewpoint(data.get("viewpoint", "oblique"), where)
    tablecloth = data.get("tablecloth", "white")
    if not isinstance(tablecloth, str) or tablecloth not in TABLECLOTHS:
        raise SceneFileError(f"{where}: field 'tablecloth' is {tablecloth!r}; known: {', '.join(TABLECLOTHS)}")
    lighting = Lighting()
    if "lighting" in data:
        lighting = _parse_lighting(data["lighting"], f"{where}: field 'lighting'")
    floor = DEFAULT_FLOOR
    if "floor" in data:
        floor = _parse_color(data["floor"], f"{where}: field 'floor'")
    held = data.get("held")
    if held is not None:
        if not isinstance(held, str):
            raise SceneFileError(f"{where}: field 'held' must be an object name")
        if held not in CATALOG:
            raise UnknownObjectError(held, list(CATALOG), f"{where}: field 'held'")
        if not CATALOG[held].graspable:
            graspable = ", ".join(n for n, t in CATALOG.items() if t.graspable)
            raise SceneFileError(f"{where}: field 'held' is {held!r}, which the gripper cannot hold; graspable: {graspable}")
        if held in names or held in {o.key for o in objects}:
            raise SceneFileError(f"{where}: field 'held' is {held!r}, which is also on the table; use another object")
    return SceneSpec(objects=objects, viewpoint=viewpoint, tablecloth=tablecloth, lighting=lighting, held=held,
                     floor=floor)


def _number(value: Any, field_name: str, low: float = -math.inf, high: float = math.inf, unit: str = "") -> float:
    """A finite number in low..high, or a SceneFileError naming the field and the range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneFileError(f"{field_name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise SceneFileError(f"{field_name} must be a finite number, got {value!r}")
    if not low <= value <= high:
        raise SceneFileError(f"{field_name} is {value!r}; give a number in {low:g}..{high:g}{' ' + unit if unit else ''}")
    return float(value)


def _triple(value: Any, field_name: str, low: float = -math.inf, high: float = math.inf) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise SceneFileError(f"{field_name} must be a list of three numbers, got {value!r}")
    return tuple(_number(v, field_name, low, high) for v in value)


def _parse_lighting(raw: Any, where: str) -> Lighting:
    """The lighting object, every field present, finite and in range (see `LIGHT_RANGE`)."""
    needed = ("direction", "color", "ambient", "diffuse", "specular", "shadow")
    if not isinstance(raw, dict) or any(k not in raw for k in needed):
        raise SceneFileError(f"{where} is malformed; it needs {', '.join(needed)}")
    direction = _triple(raw["direction"], f"{where}.direction")
    if math.hypot(*direction) < 1e-6:
        raise SceneFileError(f"{where}.direction is [0, 0, 0]; give the direction the light comes from, e.g. [0, 0, 1]")
    color = _triple(raw["color"], f"{where}.color", *LIGHT_RANGE)
    ambient, diffuse, specular = (_number(raw[k], f"{where}.{k}", *LIGHT_RANGE) for k in ("ambient", "diffuse", "specular"))
    if not isinstance(raw["shadow"], bool):
        raise SceneFileError(f"{where}.shadow must be true or false")
    return Lighting(direction=direction, color=color, ambient=ambient, diffuse=diffuse, specular=specular,
                    shadow=raw["shadow"])


def _parse_object(item: Any, where: str) -> PlacedObject:
    if not isinstance(item, dict):
        raise SceneFileError(f"{where} must be an object with 'name' and 'position'")
    unknown_fields = set(item) - {"name", "position", "yaw", "color", "z", "scale", "id"}
    if unknown_fields:
        raise SceneFileError(f"{where}: unknown field(s) {', '.join(sorted(unknown_fields))}; "
                             "allowed: name, position, yaw, color, z, scale, id")
    name = item.get("name")
    if not isinstance(name, str):
        raise SceneFileError(f"{where}.name must be a catalog name (see `assistant scene objects`)")
    if name not in CATALOG:
        raise UnknownObjectError(name, list(CATALOG), f"{where}.name")
    position = item.get("position")
    if not isinstance(position, list) or len(position) != 2:
        raise SceneFileError(f"{where}.position must be [x, y] in metres")
    x, y = (_number(v, f"{where}.position") for v in position)
    (x_lo, x_hi), (y_lo, y_hi) = _table_bounds()
    if not (x_lo <= x <= x_hi and y_lo <= y <= y_hi):
        raise SceneFileError(f"{where}.position [{x}, {y}] is off the table (x {x_lo:.2f}..{x_hi:.2f}, "
                             f"y {y_lo:.2f}..{y_hi:.2f})")
    yaw = _number(item.get("yaw", 0.0), f"{where}.yaw", -MAX_YAW, MAX_YAW, "radians")
    color = _parse_color(item["color"], f"{where}.color") if "color" in item else None
    z = None
    if "z" in item:
        z = _number(item["z"], f"{where}.z")
        if z < TABLE_HEIGHT - 1e-6:
            raise SceneFileError(f"{where}.z is {z}, below the table top at {TABLE_HEIGHT}")
        if z > TABLE_HEIGHT + MAX_Z_ABOVE_TABLE:
            raise SceneFileError(f"{where}.z is {z}, more than {MAX_Z_ABOVE_TABLE:g} m above the table top at "
                                 f"{TABLE_HEIGHT}; give the height of the object's bottom in metres")
    scale = None
    if "scale" in item:
        raw = item["scale"]
        if not isinstance(raw, list) or len(raw) != 3:
            raise SceneFileError(f"{where}.scale must be [sx, sy, sz], factors on the catalog size")
        scale = tuple(_number(v, f"{where}.scale") for v in raw)
        if any(not (MIN_SCALE <= f <= MAX_SCALE) for f in scale):
            raise SceneFileError(f"{where}.scale {list(scale)} is outside {MIN_SCALE:g}..{MAX_SCALE:g}; "
                                 "give factors on the catalog size such as [1.2, 0.9, 1.0]")
        extent = [f * s for f, s in zip(scale, CATALOG[name].size)]
        if any(not (MIN_EXTENT <= e <= MAX_EXTENT) for e in extent):
            raise SceneFileError(f"{where}.scale {list(scale)} makes the {name} "
                                 f"{' x '.join(f'{e * 100:.1f}' for e in extent)} cm; each side must lie in "
                                 f"{MIN_EXTENT * 100:g}..{MAX_EXTENT * 100:g} cm")
    object_id = None
    if "id" in item:
        object_id = item["id"]
        if not isinstance(object_id, str) or not OBJECT_ID.fullmatch(object_id):
            raise SceneFileError(f"{where}.id is {object_id!r}; give lower-case letters, digits and '_' (up to 32, "
                                 "starting with a letter), e.g. \"red_mug\"")
        if object_id in CATALOG and object_id != name:
            raise SceneFileError(f"{where}.id is {object_id!r}, the name of another object type; choose another id")
    placed = PlacedObject(name=name, position=(x, y), yaw=yaw, color=color, z=z, scale=scale, id=object_id)
    _check_footprint(placed, where)
    return placed


def _with_ids(objects: tuple[PlacedObject, ...], where: str) -> tuple[PlacedObject, ...]:
    """Every object of a type that appears more than once without an id gets one ("mug_1", "mug_2", in file
    order, skipping ids already taken); an id given twice is refused naming both objects."""
    counts: dict[str, int] = {}
    for obj in objects:
        counts[obj.name] = counts.get(obj.name, 0) + 1
    taken = {o.id for o in objects if o.id is not None}
    result, seen = [], {}
    for i, obj in enumerate(objects):
        if obj.id is None and counts[obj.name] > 1:
            k = 1
            while f"{obj.name}_{k}" in taken:
                k += 1
            obj = replace(obj, id=f"{obj.name}_{k}")
            taken.add(obj.id)
        if obj.key in seen:
            raise SceneFileError(f"{where}: objects[{seen[obj.key]}] and objects[{i}] are both {obj.key!r}; give each "
                                 "object of one type its own 'id' (or leave the ids out to have them numbered)")
        seen[obj.key] = i
        result.append(obj)
    return tuple(result)


def footprint_half_extents(obj: PlacedObject) -> tuple[float, float, float]:
    """Half the x and y extent of the object's footprint at its yaw (a disc for round shapes), and its height."""
    otype = CATALOG[obj.name]
    sx, sy, sz = (f * e for f, e in zip(obj.scale or (1.0, 1.0, 1.0), otype.size))
    if otype.shape in ROUND_SHAPES:
        return max(sx, sy) / 2, max(sx, sy) / 2, sz
    c, s = abs(math.cos(obj.yaw)), abs(math.sin(obj.yaw))
    return (c * sx + s * sy) / 2, (s * sx + c * sy) / 2, sz


def check_robot_clearance(spec: SceneSpec, where: str = "scene") -> None:
    """Refuse a scene with an object in the robot's strip at the far edge (`ROBOT_ZONE`), naming it.

    For scenes a robot works in (run, study replay, evaluation): the arm would knock such an
    object over while it is set up or moves, and the trial would be judged on a scene nobody
    asked for. Camera-only scenes (datasets) may use the whole table.
    """
    for i, obj in enumerate(spec.objects):
        hx, _, height = footprint_half_extents(obj)
        zone = robot_zone_x(height if obj.z is None else obj.z - TABLE_HEIGHT + height)
        x, y = obj.position
        if x + hx > zone:
            raise SceneFileError(f"{where}: objects[{i}].position [{x:g}, {y:g}] puts the {obj.name} into the robot's "
                                 f"place at the far edge of the table (x >= {zone:.2f} for its height), where the arm "
                                 f"would knock it over; move it to x <= {zone - hx:.2f}")


def _check_footprint(obj: PlacedObject, where: str) -> None:
    """Refuse an object whose footprint hangs over the table edge: physics would push it off before any instruction."""
    hx, hy, height = footprint_half_extents(obj)
    name = obj.name
    x, y = obj.position
    (x_lo, x_hi), (y_lo, y_hi) = _table_bounds()
    m = TABLE_EDGE_MARGIN
    if x - hx < x_lo + m or x + hx > x_hi - m or y - hy < y_lo + m or y + hy > y_hi - m:
        raise SceneFileError(f"{where}.position [{x:g}, {y:g}] lets the {name} hang over the table edge; keep its "
                             f"centre within x {x_lo + m + hx:.2f}..{x_hi - m - hx:.2f}, "
                             f"y {y_lo + m + hy:.2f}..{y_hi - m - hy:.2f} (and x <= "
                             f"{robot_zone_x(height) - hx:.2f} where a robot works: it stands at the far edge)")


def _parse_color(raw: Any, where: str) -> RGBA:
    if not isinstance(raw, list) or len(raw) not in (3, 4):
        raise SceneFileError(f"{where} must be [r, g, b] or [r, g, b, a] in 0..1")
    values = [_number(v, where) for v in raw]
    if any(v < 0 or v > 1 for v in values):
        raise SceneFileError(f"{where} values must lie in 0..1")
    return tuple(values + [1.0] * (4 - len(values)))


def _parse_viewpoint(raw: Any, where: str) -> Viewpoint:
    named = named_viewpoints(TABLE_HEIGHT)
    if isinstance(raw, str):
        if raw not in named:
            raise SceneFileError(f"{where}: field 'viewpoint' is {raw!r}; named viewpoints: {', '.join(named)}")
        return named[raw]
    if isinstance(raw, dict):
        try:
            viewpoint = Viewpoint.from_json({"name": "custom", **raw})
        except (KeyError, TypeError, ValueError) as error:
            raise SceneFileError(f"{where}: field 'viewpoint' is malformed ({error}); it needs target, distance, "
                                 "azimuth, elevation") from None
        field_name = f"{where}: field 'viewpoint'"
        _triple(raw["target"], f"{field_name}.target")
        for key, (low, high, unit) in VIEWPOINT_RANGES.items():
            if key in raw:
                _number(raw[key], f"{field_name}.{key}", low, high, unit)
        return viewpoint
    raise SceneFileError(f"{where}: field 'viewpoint' must be a name ({', '.join(named)}) or an object")


def _table_bounds() -> tuple[tuple[float, float], tuple[float, float]]:
    cx, cy = TABLE_TOP_CENTER
    sx, sy = TABLE_TOP_SIZE
    return (cx - sx / 2, cx + sx / 2), (cy - sy / 2, cy + sy / 2)
