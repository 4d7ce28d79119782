"""Same-colour distractors: does a placement map follow the reference, or anything of its colour?

A map learned from images may key on colour: "in front of the box" drawn in front of another
object of the box's green. Each case here is a generated scene built to tempt that mistake:
- a reference (a support or container that cannot be held: box, tray, bowl, basket, plate, brick,
  book) near the middle of the workspace, in a colour of its palette;
- a distractor of another of those types, painted the *same* colour, its centre 20-26 cm away in a
  random direction (far enough that no relation to the reference would put the subject there);
- one to three small graspable objects elsewhere, as clutter;
- the oblique camera, a random tablecloth (held-out ones included).

For every relation the reference affords (the four directions always, *on top* for supports,
*inside* for containers) the provider's map is computed from the camera frame and the
reference's box, exactly as `assistant run` does, and its mode (the argmax pixel) is lifted to
3-D with the depth image. The case counts as *drawn to the distractor* when that point lies
nearer the distractor's footprint than the reference's (distances on the table plane, 0 inside a
footprint). The footprints come from the simulator: this is a rating, not a decision.

A map's mode may lie where nothing can be placed (beyond the table, on another object); the
sampler never draws there. So each map is rated twice: at its mode, and at its mode among the
places the sampler may choose (`placement.sampler.placement_mask` on the perceived scene, for a
held object of a mug's size, reach left out because it is the robot's): what the assistant
would aim at first.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from assistant.errors import AssistantError
from assistant.perception.boxes import boxes_from_segmentation
from assistant.perception.projection import pixels_to_world
from assistant.pipeline.run import make_provider
from assistant.pipeline.scene_knowledge import scene_model
from assistant.placement.sampler import held_radius, placement_mask
from assistant.relation import Relation
from assistant.scene.camera import named_viewpoints
from assistant.scene.catalog import CATALOG
from assistant.scene.geometry import signed_distance_to_polygon
from assistant.scene.scene_file import PlacedObject, SceneSpec
from assistant.scene.surfaces import TABLECLOTHS
from assistant.scene.world import TABLE_HEIGHT

REFERENCE_TYPES = ("box", "tray", "bowl", "basket", "plate", "brick", "book")
"""Large objects the arm cannot hold: the references of the paper's study, and the likely look-alikes."""
DISTRACTOR_GAP = (0.20, 0.26)
"""Centre distance of the distractor from the reference, metres."""
HELD_OBJECT = "mug"
"""The object the cases imagine placing: its size sets the clearance of the placeable pixels."""


@dataclass(frozen=True)
class DistractorCase:
    seed: int
    reference: str
    distractor: str
    scene: SceneSpec

    @property
    def relations(self) -> tuple[Relation, ...]:
        """The relations the reference affords."""
        otype = CATALOG[self.reference]
        extra = ((Relation.ON_TOP,) if otype.support else ()) + ((Relation.INSIDE,) if otype.container else ())
        return (Relation.LEFT, Relation.RIGHT, Relation.IN_FRONT, Relation.BEHIND) + extra


def _radius(name: str) -> float:
    x, y, _ = CATALOG[name].size
    return 0.5 * math.hypot(x, y)


def _place_pair(rng: np.random.Generator, reference: str, distractor: str):
    """Centres for the reference near the middle and the distractor at the gap, or None if they do not fit."""
    for _ in range(50):
        ref_xy = (float(rng.uniform(0.44, 0.56)), float(rng.uniform(-0.10, 0.10)))
        angle, gap = float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(*DISTRACTOR_GAP))
        gap = max(gap, _radius(reference) + _radius(distractor) + 0.02)
        dis_xy = (ref_xy[0] + gap * math.cos(angle), ref_xy[1] + gap * math.sin(angle))
        if 0.32 <= dis_xy[0] <= 0.70 and abs(dis_xy[1]) <= 0.24:
            return ref_xy, dis_xy
    return None


def distractor_case(seed: int, same_colour: bool = True) -> DistractorCase:
    """Case `seed`: deterministic, independent of every other case.

    `same_colour=False` is the control: the same scene, but the distractor wears the colour of
    its own palette farthest from the reference's, so a paired comparison isolates what the
    shared colour does.
    """
    rng = np.random.default_rng([seed, 0xD157])
    while True:  # a pair too large for the workspace at this gap is drawn again
        reference, distractor = (str(n) for n in rng.choice(REFERENCE_TYPES, size=2, replace=False))
        placed = _place_pair(rng, reference, distractor)
        if placed is not None:
            break
    ref_xy, dis_xy = placed
    palette = CATALOG[reference].colors
    color = tuple(float(c) for c in palette[int(rng.integers(len(palette)))])
    distractor_color = color
    if not same_colour:
        distractor_color = max(CATALOG[distractor].colors, key=lambda c: math.dist(c[:3], color[:3]))
    objects = [PlacedObject(reference, ref_xy, float(rng.uniform(-0.4, 0.4)), color),
               PlacedObject(distractor, dis_xy, float(rng.uniform(-0.4, 0.4)), distractor_color)]
    small = [n for n, t in CATALOG.items() if t.graspable and not t.container]
    for name in rng.choice(small, size=int(rng.integers(1, 4)), replace=False):
        for _ in range(100):
            xy = (float(rng.uniform(0.32, 0.68)), float(rng.uniform(-0.24, 0.24)))
            if all(math.dist(xy, o.position) > _radius(str(name)) + _radius(o.name) + 0.03 for o in objects):
                objects.append(PlacedObject(str(name), xy, float(rng.uniform(-math.pi, math.pi))))
                break
    tablecloth = str(rng.choice(sorted(TABLECLOTHS)))
    scene = SceneSpec(tuple(objects), named_viewpoints(TABLE_HEIGHT)["oblique"], tablecloth=tablecloth)
    return DistractorCase(seed, reference, distractor, scene)


@dataclass(frozen=True)
class DistractorResult:
    seed: int
    reference: str
    distractor: str
    relation: Relation
    to_reference: float
    """Metres from the map's mode to the reference's footprint (0 on or inside it)."""
    to_distractor: float
    place_to_reference: float | None
    """The same from the map's mode among the placeable pixels (None: no pixel is placeable)."""
    place_to_distractor: float | None

    @property
    def drawn_to_distractor(self) -> bool:
        return self.to_distractor < self.to_reference

    @property
    def place_drawn_to_distractor(self) -> bool | None:
        if self.place_to_reference is None or self.place_to_distractor is None:
            return None
        return self.place_to_distractor < self.place_to_reference


@dataclass(frozen=True)
class DistractorReport:
    heatmaps: str
    results: tuple[DistractorResult, ...]
    seconds: float
    same_colour: bool = True
    """False: the control, the distractor in another colour."""

    def rate(self, relation: Relation | None = None, placeable: bool = False) -> float | None:
        """Share of maps drawn to the distractor (at the mode, or at the placeable mode)."""
        chosen = [r for r in self.results if relation is None or r.relation is relation]
        drawn = [r.place_drawn_to_distractor if placeable else r.drawn_to_distractor for r in chosen]
        drawn = [d for d in drawn if d is not None]
        return sum(drawn) / len(drawn) if drawn else None

    def median_to_reference(self, placeable: bool = False) -> float | None:
        values = [r.place_to_reference if placeable else r.to_reference for r in self.results]
        values = [v for v in values if v is not None]
        return float(np.median(values)) if values else None

    def to_json(self) -> dict:
        def rounded(value: float | None) -> float | None:
            return None if value is None else round(value, 4)

        return {"heatmaps": self.heatmaps, "distractor_colour": "same" if self.same_colour else "different",
                "cases": len({r.seed for r in self.results}), "maps": len(self.results),
                "drawn_to_distractor": self.rate(),
                "per_relation": {rel.value: self.rate(rel) for rel in Relation},
                "median_to_reference_m": self.median_to_reference(),
                "placeable": {"maps": sum(r.place_to_reference is not None for r in self.results),
                              "drawn_to_distractor": self.rate(placeable=True),
                              "per_relation": {rel.value: self.rate(rel, placeable=True) for rel in Relation},
                              "median_to_reference_m": self.median_to_reference(placeable=True)},
                "seconds": round(self.seconds, 1),
                "results": [{"seed": r.seed, "reference": r.reference, "distractor": r.distractor,
                             "relation": r.relation.value, "to_reference": round(r.to_reference, 4),
                             "to_distractor": round(r.to_distractor, 4),
                             "place_to_reference": rounded(r.place_to_reference),
                             "place_to_distractor": rounded(r.place_to_distractor)} for r in self.results]}


def _distances(pixel: tuple[int, int], observation, footprints: dict[str, np.ndarray]) -> dict[str, float] | None:
    """Table-plane metres from the point under `pixel` (v, u) to each footprint; None without depth there."""
    v, u = pixel
    depth = float(observation.depth[v, u])
    if not np.isfinite(depth) or depth <= 0:
        return None
    point = pixels_to_world(np.array([u]), np.array([v]), np.array([depth]), observation.intrinsics,
                            observation.world_T_camera)[0, :2]
    return {name: max(float(signed_distance_to_polygon(point[None], outline)[0]), 0.0)
            for name, outline in footprints.items()}


def evaluate_distractors(heatmaps: str, count: int, first_seed: int = 0, progress: bool = True,
                         same_colour: bool = True) -> DistractorReport:
    """Cases first_seed .. first_seed + count - 1 through the provider `heatmaps` (model, oracle, uniform, auto)."""
    started = time.perf_counter()
    results: list[DistractorResult] = []
    radius = held_radius(CATALOG[HELD_OBJECT].size)
    for seed in tqdm(range(first_seed, first_seed + count), desc="distractor cases", unit="case", disable=not progress):
        case = distractor_case(seed, same_colour)
        world = case.scene.build()
        try:
            observation = world.render(case.scene.viewpoint)
            bodies = {name: handle.body for name, handle in world.objects.items()}
            visible = boxes_from_segmentation(observation.segmentation, bodies)
            if case.reference not in visible:
                continue  # hidden behind the distractor: nothing to ask about
            provider, _ = make_provider(heatmaps, world)
            maps = provider.predict(observation, case.reference, visible[case.reference][0])
            footprints = {name: world.geometry(name).footprint() for name in (case.reference, case.distractor)}
            scene = scene_model(world, observation, "perceived")
            for relation in case.relations:
                channel = maps.of(relation)
                distance = _distances(np.unravel_index(int(np.argmax(channel)), channel.shape), observation, footprints)
                if distance is None:
                    continue  # the sensor has no depth at the mode: no point to rate
                try:
                    allowed = placement_mask(scene, case.reference, relation, radius)[0].allowed
                except AssistantError:  # the reference was not perceived: nowhere to place
                    allowed = np.zeros(channel.shape, bool)
                place = None
                if allowed.any():
                    masked = np.where(allowed, channel, -np.inf)
                    place = _distances(np.unravel_index(int(np.argmax(masked)), channel.shape), observation, footprints)
                place = place or {}
                results.append(DistractorResult(seed, case.reference, case.distractor, relation,
                                                distance[case.reference], distance[case.distractor],
                                                place.get(case.reference), place.get(case.distractor)))
        finally:
            world.close()
    return DistractorReport(heatmaps, tuple(results), time.perf_counter() - started, same_colour)
