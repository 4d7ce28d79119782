"""Random tabletop scenes in which a chosen relation is formed, checked by the oracle after physics.

Each scene is built around a *primary pair* (subject, reference) set up to form a target
relation; the dataset cycles the target through the six relations, so primary pairs are
balanced. Distractor objects (and sometimes a second stack) fill the rest of the table. After
the scene settles, the oracle must confirm the primary relation in the canonical view, or the
attempt is thrown away and the next one is tried.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import numpy as np

from assistant.errors import SimulationError
from assistant.relation import DIRECTIONAL, Relation
from assistant.scene.camera import CameraSettings, Viewpoint, named_viewpoints
from assistant.scene.catalog import ObjectType, object_types
from assistant.scene.geometry import OrientedBox, polygon_gap
from assistant.scene.relations import ViewerFrame, judge
from assistant.scene.scene_file import PlacedObject, SceneSpec
from assistant.scene.surfaces import Lighting, tablecloths
from assistant.scene.world import TABLE_HEIGHT, WORKSPACE, World

MAX_SIZE_JITTER = 0.5
"""Largest `GeneratorConfig.size_jitter`: beyond it objects could shrink to half their size and less."""

RANDOM_SHAPE_FOOTPRINT = (0.10, 0.32)
"""Side lengths (metres) a random-shape reference draws from, x and y apart (round ones: one diameter)."""
RANDOM_SHAPE_HEIGHT = {"container": (0.03, 0.13), "support": (0.012, 0.12)}
"""Heights (metres) a random-shape container (rim) or support (top) draws from: the ranges overlap,
so that only the rim tells one from the other."""

_DIRECTION_ANGLE = {Relation.RIGHT: 0.0, Relation.BEHIND: 90.0, Relation.LEFT: 180.0, Relation.IN_FRONT: -90.0}


@dataclass(frozen=True)
class GeneratorConfig:
    """What scenes may contain."""

    min_objects: int = 2
    max_objects: int = 6
    held_out: bool = False
    """Use the held-out object types and tablecloths (the test split) instead of the seen ones."""
    max_attempts: int = 25
    second_stack_probability: float = 0.6
    size_jitter: float = 0.0
    """Draw every object at another size: footprint x U(1 - j, 1 + j) (boxes also stretched in
    aspect by up to j / 2), height x U(1 - j, 1 + j) (meshes and spheres scale uniformly). 0 keeps
    the catalog sizes and draws nothing, so datasets made without it are reproduced exactly."""
    random_shapes: float = 0.0
    """Probability that a container or support which cannot be held (tray, box, book...) is drawn,
    for one scene, at a random size (`RANDOM_SHAPE_FOOTPRINT`, `RANDOM_SHAPE_HEIGHT`) in a random
    colour: with 4-5 seen types per kind, a RelNet can tell *inside* from *on top* by which type
    it sees; over random shapes only the rim says it. 0 draws nothing (datasets reproduced exactly)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.size_jitter <= MAX_SIZE_JITTER:
            raise ValueError(f"size_jitter must lie in 0..{MAX_SIZE_JITTER}, got {self.size_jitter}")
        if not 0.0 <= self.random_shapes <= 1.0:
            raise ValueError(f"random_shapes is a probability in 0..1, got {self.random_shapes}")


@dataclass(frozen=True)
class SceneTypes:
    """The object types one scene draws from, as drawn for it."""

    types: list[ObjectType]
    scale: dict[str, tuple[float, float, float] | None]
    """Per type, its size factors against the catalog (None: the catalog's size)."""
    random_shapes: frozenset[str]
    """Types drawn as random shapes: their colour is drawn at random too."""

    def color(self, rng: np.random.Generator, otype: ObjectType):
        return _random_color(rng) if otype.name in self.random_shapes else _color(rng, otype)

    def place(self, rng: np.random.Generator, otype: ObjectType, xy, yaw: float) -> PlacedObject:
        """`otype` at (x, y, yaw) in its colour and size for this scene."""
        return PlacedObject(otype.name, tuple(xy), yaw, self.color(rng, otype), scale=self.scale[otype.name])


@dataclass(frozen=True)
class GeneratedScene:
    """A scene that formed its target relation: the spec and its primary pair."""

    spec: SceneSpec
    subject: str
    reference: str
    relation: Relation
    attempts: int


def canonical_viewer() -> ViewerFrame:
    """The viewer frame of the named viewpoints (they all look along +x)."""
    return ViewerFrame.from_camera_pose(named_viewpoints(TABLE_HEIGHT)["oblique"].world_T_camera())


def _fits_inside(subject: ObjectType, container: ObjectType) -> bool:
    ix, iy, _ = container.interior_size
    sx, sy, _ = subject.size
    return max(sx, sy) < min(ix, iy) - 0.01 and not subject.container


def _fits_on(subject: ObjectType, support: ObjectType) -> bool:
    sx, sy, _ = subject.size
    return max(sx, sy) < min(support.size[0], support.size[1]) * 0.9 and subject.name != support.name


def _footprint(name_type: ObjectType, xy: tuple[float, float], yaw: float) -> np.ndarray:
    return OrientedBox.upright((xy[0], xy[1], 0.0), name_type.size, yaw).footprint()


class SceneGenerator:
    """Draws scenes from a seeded generator; the same seed gives the same scenes."""

    def __init__(self, config: GeneratorConfig = GeneratorConfig()) -> None:
        self.config = config
        self.types = object_types(held_out=config.held_out)
        self.surfaces = tablecloths(held_out=config.held_out)
        self.viewer = canonical_viewer()

    # -- sizes ----------------------------------------------------------------------------
    def _scene_types(self, rng: np.random.Generator) -> SceneTypes:
        """The types of one scene, each one's size factors (None: the catalog's) and which are random shapes."""
        j, p = self.config.size_jitter, self.config.random_shapes
        factors: dict[str, tuple[float, float, float] | None] = {t.name: None for t in self.types}
        if j > 0.0:
            factors = {t.name: jitter_factors(rng, t, j) for t in self.types}
        random_shapes: set[str] = set()
        if p > 0.0:
            for t in self.types:
                if (t.container or t.support) and not t.graspable and rng.random() < p:
                    factors[t.name] = random_shape_factors(rng, t)
                    random_shapes.add(t.name)
        types = [t if factors[t.name] is None else t.scaled(factors[t.name]) for t in self.types]
        return SceneTypes(types, factors, frozenset(random_shapes))

    # -- choosing the primary pair ---------------------------------------------------------
    def _choose_pair(self, rng: np.random.Generator, relation: Relation,
                     types: list[ObjectType]) -> tuple[ObjectType, ObjectType]:
        graspable = [t for t in types if t.graspable]
        if relation is Relation.INSIDE:
            references = [t for t in types if t.container and any(_fits_inside(s, t) for s in graspable)]
            reference = references[rng.integers(len(references))]
            subjects = [s for s in graspable if _fits_inside(s, reference)]
        elif relation is Relation.ON_TOP:
            references = [t for t in types if t.support and any(_fits_on(s, t) for s in graspable)]
            reference = references[rng.integers(len(references))]
            subjects = [s for s in graspable if _fits_on(s, reference)]
        else:
            reference = types[rng.integers(len(types))]
            subjects = [s for s in graspable if s.name != reference.name]
        if not subjects:
            raise SimulationError(f"no object type can be the subject of {relation.value} here")
        return subjects[rng.integers(len(subjects))], reference

    def _subject_position(self, rng, relation: Relation, subject: ObjectType, reference: ObjectType,
                          ref_xy: np.ndarray, ref_yaw: float) -> np.ndarray:
        rotation = np.array([[math.cos(ref_yaw), -math.sin(ref_yaw)], [math.sin(ref_yaw), math.cos(ref_yaw)]])
        if relation in (Relation.INSIDE, Relation.ON_TOP):
            if relation is Relation.INSIDE:
                ix, iy, _ = reference.interior_size
            else:
                ix, iy = reference.size[0], reference.size[1]
            slack = np.maximum((np.array([ix, iy]) - max(subject.size[0], subject.size[1])) / 2 - 0.005, 0.0)
            local = rng.uniform(-slack, slack) * 0.8
            return ref_xy + rotation @ local
        angle = math.radians(_DIRECTION_ANGLE[relation] + rng.uniform(-25, 25))
        direction = math.cos(angle) * self.viewer.right + math.sin(angle) * self.viewer.forward
        gap = rng.uniform(0.03, 0.18)
        # walk outwards until the footprints are `gap` apart
        distance = 0.5 * (max(reference.size[:2]) + max(subject.size[:2])) * 0.5
        ref_fp = _footprint(reference, tuple(ref_xy), ref_yaw)
        for _ in range(60):
            xy = ref_xy + direction * distance
            if polygon_gap(_footprint(subject, tuple(xy), 0.0), ref_fp) >= gap:
                break
            distance += 0.01
        return xy

    # -- a whole scene ---------------------------------------------------------------------
    def sample_spec(self, rng: np.random.Generator, relation: Relation) -> tuple[SceneSpec, str, str]:
        """An unsettled scene spec with a primary pair set up for `relation`."""
        config = self.config
        drawn = self._scene_types(rng)
        types = drawn.types
        subject, reference = self._choose_pair(rng, relation, types)
        (x_lo, x_hi), (y_lo, y_hi) = WORKSPACE
        margin = 0.08
        ref_xy = np.array([rng.uniform(x_lo + margin, x_hi - margin), rng.uniform(y_lo + margin, y_hi - margin)])
        ref_yaw = float(rng.uniform(-math.pi, math.pi))
        subject_xy = self._subject_position(rng, relation, subject, reference, ref_xy, ref_yaw)
        placed = [drawn.place(rng, reference, ref_xy, ref_yaw)]
        placed.append(drawn.place(rng, subject, subject_xy, float(rng.uniform(-math.pi, math.pi))))
        footprints = [_footprint(reference, tuple(ref_xy), ref_yaw)]
        if relation in DIRECTIONAL:
            footprints.append(_footprint(subject, tuple(subject_xy), placed[1].yaw))
        used = {reference.name, subject.name}
        n_objects = int(rng.integers(config.min_objects, config.max_objects + 1))

        # optionally more stacks (on_top or inside) among the distractors, so that support and
        # containment pairs are not drowned by the directions every other pair forms
        for _ in range(2):
            if n_objects - len(placed) < 2 or rng.random() >= config.second_stack_probability:
                break
            stack_relation = Relation.ON_TOP if rng.random() < 0.5 else Relation.INSIDE
            s2 = r2 = None
            for _ in range(6):  # a pair of types not used yet
                s2, r2 = self._choose_pair(rng, stack_relation, types)
                if not {s2.name, r2.name} & used:
                    break
            if s2 is not None and r2 is not None and not {s2.name, r2.name} & used:
                xy = self._free_spot(rng, r2, footprints)
                if xy is not None:
                    yaw = float(rng.uniform(-math.pi, math.pi))
                    sxy = self._subject_position(rng, stack_relation, s2, r2, xy, yaw)
                    placed.append(drawn.place(rng, r2, xy, yaw))
                    placed.append(drawn.place(rng, s2, sxy, float(rng.uniform(-math.pi, math.pi))))
                    footprints.append(_footprint(r2, tuple(xy), yaw))
                    used |= {s2.name, r2.name}

        candidates = [t for t in types if t.name not in used]
        rng.shuffle(candidates)
        for otype in candidates:
            if len(placed) >= n_objects:
                break
            xy = self._free_spot(rng, otype, footprints)
            if xy is None:
                continue
            yaw = float(rng.uniform(-math.pi, math.pi))
            placed.append(drawn.place(rng, otype, xy, yaw))
            footprints.append(_footprint(otype, tuple(xy), yaw))
            used.add(otype.name)

        spec = SceneSpec(
            objects=tuple(placed),
            viewpoint=named_viewpoints(TABLE_HEIGHT)["oblique"],
            tablecloth=self.surfaces[rng.integers(len(self.surfaces))].name,
            lighting=Lighting.random(rng),
            floor=_room_floor(rng),
        )
        return spec, subject.name, reference.name

    def _free_spot(self, rng, otype: ObjectType, footprints: list[np.ndarray], clearance: float = 0.02):
        (x_lo, x_hi), (y_lo, y_hi) = WORKSPACE
        for _ in range(30):
            xy = np.array([rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi)])
            candidate = _footprint(otype, tuple(xy), 0.0)
            if all(polygon_gap(candidate, fp) > clearance + 0.01 for fp in footprints):
                return xy
        return None

    def generate(self, rng: np.random.Generator, relation: Relation, camera: CameraSettings | None = None) -> tuple[GeneratedScene, World]:
        """A settled world whose primary pair forms `relation` (the caller closes the world)."""
        for attempt in range(1, self.config.max_attempts + 1):
            spec, subject, reference = self.sample_spec(rng, relation)
            if not all(_in_view(obj.position) for obj in spec.objects):
                continue
            world = spec.build(camera=camera)
            verdict = judge(world.geometry(subject), world.geometry(reference), self.viewer)
            upright = all(world.pose(name)[1][2, 2] > 0.7 for name in (subject, reference))
            if verdict.holds(relation) and upright:
                settled = _settled_spec(spec, world)
                return GeneratedScene(settled, subject, reference, relation, attempt), world
            world.close()
        raise SimulationError(f"could not set up a scene with {relation.value} in {self.config.max_attempts} attempts")


def scene_from_seed(seed: int, held_out: bool = False) -> SceneSpec:
    """The settled scene a seed gives (its primary relation cycles with the seed): `--scene-seed N`."""
    generator = SceneGenerator(GeneratorConfig(held_out=held_out))
    generated, world = generator.generate(np.random.default_rng(seed), list(Relation)[seed % len(Relation)])
    world.close()
    return generated.spec


def _settled_spec(spec: SceneSpec, world: World) -> SceneSpec:
    """The spec with each object at its settled (x, y, yaw): a scene file of what the camera saw."""
    objects = []
    for obj in spec.objects:
        position, _ = world.pose(obj.key)
        objects.append(PlacedObject(obj.name, (float(position[0]), float(position[1])), world.yaw(obj.key), obj.color,
                                    scale=obj.scale, id=obj.id))
    return SceneSpec(tuple(objects), spec.viewpoint, spec.tablecloth, spec.lighting, spec.held, spec.floor)


def jitter_factors(rng: np.random.Generator, otype: ObjectType, jitter: float) -> tuple[float, float, float]:
    """Per-axis size factors of one instance (see `GeneratorConfig.size_jitter`)."""
    footprint = float(rng.uniform(1 - jitter, 1 + jitter))
    height = float(rng.uniform(1 - jitter, 1 + jitter))
    if otype.shape in ("mesh", "sphere") or len(set(otype.size)) == 1:  # meshes keep proportions, a cube stays a cube
        return (footprint, footprint, footprint)
    if otype.shape in ("box", "open_box"):
        aspect = float(rng.uniform(1 - jitter / 2, 1 + jitter / 2))
        return (footprint * aspect, footprint / aspect, height)
    return (footprint, footprint, height)


def random_shape_factors(rng: np.random.Generator, otype: ObjectType) -> tuple[float, float, float]:
    """Size factors that give `otype` a random footprint and height (see `GeneratorConfig.random_shapes`)."""
    lo, hi = RANDOM_SHAPE_FOOTPRINT
    x = float(rng.uniform(lo, hi))
    y = x if otype.shape in ("round_container", "cylinder") else float(rng.uniform(lo, hi))
    z = float(rng.uniform(*RANDOM_SHAPE_HEIGHT["container" if otype.container else "support"]))
    return (x / otype.size[0], y / otype.size[1], z / otype.size[2])


def _in_view(xy: tuple[float, float], slack: float = 0.06) -> bool:
    """Inside the workspace (with some slack): seen by every viewpoint, within the arm's reach."""
    (x_lo, x_hi), (y_lo, y_hi) = WORKSPACE
    return x_lo - slack <= xy[0] <= x_hi + slack and y_lo - slack <= xy[1] <= y_hi + slack


def _room_floor(rng: np.random.Generator):
    """A floor colour of a random room: greys, wood browns, muted blues and greens."""
    hue, saturation, value = rng.uniform(0, 1), rng.uniform(0.05, 0.45), rng.uniform(0.25, 0.8)
    r, g, b = colorsys.hsv_to_rgb(hue, saturation, value)
    return (float(r), float(g), float(b), 1.0)


def _random_color(rng: np.random.Generator):
    """Any hue, from greyish to saturated, neither black nor white."""
    hue, saturation, value = rng.uniform(0, 1), rng.uniform(0.0, 0.9), rng.uniform(0.2, 0.95)
    r, g, b = colorsys.hsv_to_rgb(hue, saturation, value)
    return (float(r), float(g), float(b), 1.0)


def _color(rng: np.random.Generator, otype: ObjectType):
    base = np.array(otype.colors[rng.integers(len(otype.colors))][:3])
    jitter = np.clip(base * rng.uniform(0.85, 1.1) + rng.uniform(-0.04, 0.04, 3), 0, 1)
    return (float(jitter[0]), float(jitter[1]), float(jitter[2]), 1.0)


def scene_viewpoints(rng: np.random.Generator, views: int) -> list[Viewpoint]:
    """`views` camera poses for one scene: the named viewpoints in turn, each jittered."""
    named = list(named_viewpoints(TABLE_HEIGHT).values())
    return [named[i % len(named)].jittered(rng) for i in range(views)]
