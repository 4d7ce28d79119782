"""Which object a description means, decided from the camera: a `Referent`, or a `Clarification` to ask.

    outcome = resolve(instruction, perceived_scene, observation)
    if isinstance(outcome, Clarification):
        print(outcome.question)            # "Which mug: the red one or the blue one?"
        outcome = answer(outcome, "the red one")
    outcome.object_id                      # "mug_1"

Everything is read from the frame: an object's colour from its segmented pixels under the room's
light (`assistant.perception.color_names`), its size and place from the perceived scene model
(footprint, height, centre in the viewer's frame), its neighbours with the same relation oracle
definitions that placement is judged by (`assistant.scene.relations.judge`, fed with perceived
shapes). Nothing comes from the scene file's colours, sizes or positions.

The rules, in the order they are applied to the objects of the named type:

* colour ("the red mug"): the objects whose colour's nearest basic term is the word said; if
  none is, the one object whose nearest term is within `COLOR_TOLERANCE` of it (a white mug in
  a dim room reads almost as grey). A colour that fits nothing is asked about, never guessed.
* neighbour ("the mug next to the plate", "the mug in the bowl"): the objects that form the
  relation with some object of the landmark's type (and colour), "next to" being any of the four
  directions within the oracle's `near_gap`; of several, the nearest to its landmark (by
  `PLACE_MARGIN`), as a person means the mug nearest the plate.
* size ("the big box", "the smaller bowl"): the largest (smallest) of those left, by volume
  (seen footprint area times height), if it is at least `SIZE_RATIO` times the next.
* place ("the mug on the left", "the leftmost mug", "the front one", "the middle one"): the
  extreme of those left along the viewer's axis, at least `PLACE_MARGIN` ahead of the next.

One object left: a `Referent`. Several: a `Clarification` naming each by what tells it apart.
None: a `Clarification` saying what was not seen and what is there instead.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from assistant.language.errors import NotUnderstoodError
from assistant.language.grammar import ORDINAL_INDEX, load_vocabulary
from assistant.language.instruction import Instruction
from assistant.language.parser import Parser
from assistant.language.referring import NEXT_TO, Description
from assistant.perception.color_names import color_distances
from assistant.perception.polygons import points_in_polygon_by, polygon_area
from assistant.perception.scene_model import PerceivedObject, PerceivedScene
from assistant.relation import DIRECTIONAL, Relation
from assistant.scene.camera import Observation
from assistant.scene.geometry import polygon_centroid, polygon_gap
from assistant.scene.relations import OracleConfig, ViewerFrame, judge

COLOR_TOLERANCE = 3.0
"""How much farther (weighted CIELAB) than its nearest term a colour word may be and still name an
object, when no object's nearest term is that word."""
SIZE_RATIO = 1.2
"""The biggest must be this many times the next one's volume to be "the big one" (and the other way round)."""
PLACE_MARGIN = 0.03
"""Metres the leftmost (frontmost, ...) must be ahead of the next along the viewer's axis."""
ORACLE = OracleConfig()
"""The relation oracle's thresholds, the same that placement is judged by."""
SUPPORT_TOLERANCE = 0.02
"""How far below an object's lowest seen point a surface may lie and still be what it stands on."""


@dataclass(frozen=True)
class _Shape:
    """A perceived object in the shape the relation oracle reads (footprint, bottom, top, interior)."""

    name: str
    outline: np.ndarray
    z_min: float
    z_max: float
    interior: "_Interior | None" = None

    def footprint(self) -> np.ndarray:
        return self.outline

    def footprint_center(self) -> np.ndarray:
        return polygon_centroid(self.outline)


@dataclass(frozen=True)
class _Interior:
    outline: np.ndarray
    z_min: float

    def footprint(self) -> np.ndarray:
        return self.outline


@dataclass(frozen=True)
class ObjectFacts:
    """What the camera tells of one object: colour terms, volume, centre in the viewer's frame."""

    object_id: str
    kind: str
    colors: dict[str, float]
    """Basic colour term -> distance from the object's colour, nearest first."""
    volume: float
    """Seen footprint area times height (m^3): for comparing sizes, not a measurement (the conservative
    footprint adds a margin and a shadow of about the same width to every object, which evens out sizes)."""
    right: float
    """Centre along the viewer's right (m)."""
    forward: float
    """Centre along the viewer's forward, away from the camera (m)."""

    @property
    def color(self) -> str:
        """The nearest basic colour term ("" when no pixel of it was seen)."""
        return next(iter(self.colors), "")

    def color_margin(self, term: str) -> float:
        """How much farther `term` is than the nearest term (0 for the nearest; infinite with no pixels)."""
        if not self.colors:
            return math.inf
        return self.colors[term] - next(iter(self.colors.values()))


@dataclass(frozen=True)
class SceneFacts:
    """The facts of every object in view, and the shapes the relation oracle judges their neighbours by."""

    objects: dict[str, ObjectFacts]
    shapes: dict[str, _Shape] = field(repr=False)
    viewer: ViewerFrame = field(repr=False)

    def of_kind(self, kind: str) -> list[ObjectFacts]:
        """The objects of a type, left to right as the camera sees them."""
        return sorted((f for f in self.objects.values() if f.kind == kind), key=lambda f: f.right)

    def gap(self, subject: str, reference: str) -> float:
        """Metres between the two objects' footprints (0 when they touch or overlap)."""
        return float(polygon_gap(self.shapes[subject].footprint(), self.shapes[reference].footprint()))

    def relation_holds(self, subject: str, relation: str, reference: str) -> bool:
        """The oracle's verdict on the perceived shapes; "next to" is a direction within the oracle's `near_gap`
        (where a direction is fully clear: farther, anything on a tabletop is "beside" everything)."""
        shape, landmark = self.shapes[subject], self.shapes[reference]
        verdict = judge(shape, landmark, self.viewer, ORACLE)
        if relation == NEXT_TO:
            return any(verdict.holds(r) for r in DIRECTIONAL) and \
                polygon_gap(shape.footprint(), landmark.footprint()) <= ORACLE.near_gap
        return verdict.holds(Relation(relation))

    def seen_kinds(self) -> list[str]:
        """Every type in view with how many there are, in a fixed order ("two mugs", "a box")."""
        counts: dict[str, int] = {}
        for f in sorted(self.objects.values(), key=lambda f: f.right):
            counts[f.kind] = counts.get(f.kind, 0) + 1
        return [_count(n, kind) for kind, n in counts.items()]


@dataclass(frozen=True)
class Referent:
    """The object meant: its id in the scene, its type, and the words that picked it."""

    object_id: str
    kind: str
    description: Description

    def to_json(self) -> dict:
        return {"object_id": self.object_id, "kind": self.kind, "words": self.description.phrase()}


@dataclass(frozen=True)
class Candidate:
    """One object a clarification question offers, with the words that tell it from the others."""

    object_id: str
    label: Description
    """What tells it apart, with no type ("the red one", "the one on the left")."""

    def to_json(self) -> dict:
        return {"object_id": self.object_id, "label": self.label.phrase()}


@dataclass(frozen=True)
class Clarification:
    """A question to ask before anything moves: the words fit several objects (`ambiguous`), none of the
    type (`no_match`), or the type is not in view at all (`absent`)."""

    kind: str
    said: Description
    reason: str
    candidates: tuple[Candidate, ...]
    question: str
    facts: SceneFacts = field(repr=False)
    exclude: frozenset[str] = frozenset()

    def to_json(self) -> dict:
        return {"reason": self.reason, "kind": self.kind, "said": self.said.phrase(), "question": self.question,
                "candidates": [c.to_json() for c in self.candidates]}


def scene_facts(scene: PerceivedScene, image: Observation, exclude: Collection[str] = ()) -> SceneFacts:
    """The facts of every perceived object (those in `exclude`, e.g. the held one, left out)."""
    viewer = ViewerFrame.from_camera_pose(image.world_T_camera)
    rgb = image.rgb.reshape(-1, 3)
    facts: dict[str, ObjectFacts] = {}
    shapes: dict[str, _Shape] = {}
    bottoms = {name: _bottom(obj, scene) for name, obj in scene.objects.items()}
    for name, obj in scene.objects.items():
        if name in exclude:
            continue
        centre = polygon_centroid(obj.footprint)
        if obj.remembered:  # hidden now: its pixels show what hides it; its colour is the one seen then
            colors = color_distances(np.asarray([obj.color], float).reshape(1, 3))
        else:
            colors = color_distances(rgb[obj.pixels]) if len(obj.pixels) else {}  # none seen: no colour fits it
        facts[name] = ObjectFacts(name, obj.type_name, colors,
                                  float(polygon_area(obj.seen_footprint) * max(obj.height, 1e-3)),
                                  float(centre @ viewer.right), float(centre @ viewer.forward))
        interior = None
        if obj.interior is not None and len(obj.interior.opening) >= 3:
            interior = _Interior(obj.interior.opening, obj.interior.floor_z)
        shapes[name] = _Shape(name, obj.seen_footprint, bottoms[name], obj.top_z, interior)
    return SceneFacts(facts, shapes, viewer)


def _bottom(obj: PerceivedObject, scene: PerceivedScene) -> float:
    """Where the object stands: the highest surface under its centre (the table, another object's top, a
    container's floor) that is not above its lowest seen point. A container's wall hides a mug's bottom;
    what it stands on does not hide."""
    centre = polygon_centroid(obj.footprint)[None]
    lowest = float(np.min(obj.points[:, 2])) if len(obj.points) else obj.top_z - obj.height
    best = float(scene.plane.z_at(centre)[0])

    for other in scene.objects.values():
        if other.name == obj.name:
            continue
        surfaces = []
        if other.interior is not None and len(other.interior.opening) >= 3 and \
                points_in_polygon_by(centre, other.interior.opening)[0] >= 0:
            surfaces.append(other.interior.floor_z)
        elif len(other.top) >= 3 and points_in_polygon_by(centre, other.top)[0] >= 0:
            surfaces.append(other.top_z)
        for z in surfaces:
            if best < z <= lowest + SUPPORT_TOLERANCE:
                best = z
    return best


# -- resolving --------------------------------------------------------------------------------
def resolve(instruction: Instruction, scene: PerceivedScene, image: Observation,
            exclude: Collection[str] = ()) -> Referent | Clarification:
    """The object the instruction's reference means, or the question to ask (see the module docstring).

    `exclude` holds objects that cannot be the reference (the held one: the instruction's subject
    by default).
    """
    exclude = frozenset(exclude) | {instruction.subject}
    facts = scene_facts(scene, image, exclude)
    return resolve_description(instruction.described("reference"), facts, exclude)


def resolve_description(description: Description, facts: SceneFacts,
                        exclude: frozenset[str] = frozenset()) -> Referent | Clarification:
    """The object of `facts` a description picks, or a clarification (the pure part of `resolve`)."""
    kind = description.kind
    assert kind is not None, "a description to resolve names its type"
    everyone = facts.of_kind(kind)
    if not everyone:
        seen = facts.seen_kinds()
        what = f"I see {_listing(seen)}" if seen else "I see no object on the table"
        return Clarification(kind, description, "absent", (),
                             f"I don't see {_article(description.phrase().removeprefix('the '))}; {what}.",
                             facts, exclude)
    chosen, failed = _filter(description, everyone, facts)
    if len(chosen) == 1:
        return Referent(chosen[0].object_id, kind, description)
    if not chosen:
        candidates = _labels(everyone)
        listing = _listing([f"{_article(_adjectives(c.label) + kind)}" for c in candidates])
        question = f"I don't see {_article(description.phrase().removeprefix('the '))}; I see {listing}."
        if len(everyone) > 1:
            question += f" Which {kind}: {_choices(candidates)}?"
        else:
            question += f" Do you mean the {kind} I see?"
        return Clarification(kind, description, "no_match", candidates, question, facts, exclude)
    candidates = _labels(chosen)
    return Clarification(kind, description, "ambiguous", candidates, f"Which {kind}: {_choices(candidates)}?",
                         facts, exclude)


def answer(clarification: Clarification, text: str, parser: Parser | None = None) -> Referent | Clarification:
    """The object an answer to `clarification` picks ("the red one", "the left one", "the first"), or a
    narrower question. An answer naming another type ("the bowl") is resolved among that type. An answer
    that tells nothing apart raises a NotUnderstoodError (exit 5) saying how to answer."""
    said = (parser or _parser()).parse_answer(text)
    if said.kind is not None and said.kind != clarification.kind:
        return resolve_description(said, clarification.facts, clarification.exclude)
    said = replace(said, kind=clarification.kind)
    pool = [clarification.facts.objects[c.object_id] for c in clarification.candidates] \
        or clarification.facts.of_kind(clarification.kind)
    if said.ordinal is not None:
        if not -len(pool) <= said.ordinal < len(pool):
            raise NotUnderstoodError(f"there are only {len(pool)} to choose from; say \"the first\" or "
                                     f"\"the {'last' if len(pool) > 1 else 'first'}\"")
        picked = pool[said.ordinal]
        return Referent(picked.object_id, picked.kind, replace(said, ordinal=None, **_attributes(picked, pool)))
    chosen, _ = _filter(said, pool, clarification.facts)
    if len(chosen) == 1:
        return Referent(chosen[0].object_id, clarification.kind, said)
    if not chosen:  # the answer fits none of those offered: ask again, over every object of the type
        return resolve_description(said, clarification.facts, clarification.exclude)
    candidates = _labels(chosen)
    return Clarification(clarification.kind, said, "ambiguous", candidates,
                         f"Which {clarification.kind}: {_choices(candidates)}?", clarification.facts,
                         clarification.exclude)


@lru_cache(maxsize=1)
def _parser() -> Parser:
    return Parser(load_vocabulary())


def _filter(description: Description, pool: Sequence[ObjectFacts], facts: SceneFacts) -> tuple[list[ObjectFacts], str]:
    """The objects of `pool` the description fits, and which word ruled the last ones out ("" if none did)."""
    chosen = list(pool)
    for color in description.colors:
        exact = [f for f in chosen if f.color == color]
        near = [f for f in chosen if f.color_margin(color) <= COLOR_TOLERANCE]
        chosen = exact or (near if len(near) == 1 else [])
        if not chosen:
            return [], color
    if description.landmark is not None and description.relation is not None:
        landmarks = [f for f in facts.of_kind(description.landmark.kind) if not description.landmark.colors
                     or f.color in description.landmark.colors]
        gaps = {f.object_id: min((facts.gap(f.object_id, lm.object_id) for lm in landmarks
                                  if lm.object_id != f.object_id
                                  and facts.relation_holds(f.object_id, description.relation, lm.object_id)),
                                 default=None) for f in chosen}
        chosen = [f for f in chosen if gaps[f.object_id] is not None]
        if not chosen:
            return [], "neighbour"
        nearest = min(gaps[f.object_id] for f in chosen)  # "the mug next to the plate": the nearest of those beside it
        chosen = [f for f in chosen if gaps[f.object_id] - nearest < PLACE_MARGIN]
    if description.size is not None:
        chosen = _by_size(description.size, chosen)
    for place in description.places:
        if len(chosen) <= 1:
            break
        chosen = _by_place(place, chosen)
    return chosen, ""


def _by_size(size: str, pool: list[ObjectFacts]) -> list[ObjectFacts]:
    """The biggest ("big") or smallest ("small") of `pool`, with those too close to it to tell apart (SIZE_RATIO)."""
    if len(pool) <= 1:
        return pool
    ranked = sorted(pool, key=lambda f: f.volume, reverse=size == "big")
    extreme = ranked[0].volume

    def close(f: ObjectFacts) -> bool:
        return max(extreme, f.volume) / max(min(extreme, f.volume), 1e-12) < SIZE_RATIO

    return [f for f in ranked if f is ranked[0] or close(f)]


def _by_place(place: str, pool: list[ObjectFacts]) -> list[ObjectFacts]:
    """The object of `pool` farthest towards `place`, with those within PLACE_MARGIN of it (too close to tell)."""
    if place == "middle":
        if len(pool) < 3:
            return pool
        ranked = sorted(pool, key=lambda f: f.right)
        if len(pool) == 3 and min(ranked[1].right - ranked[0].right, ranked[2].right - ranked[1].right) >= PLACE_MARGIN:
            return [ranked[1]]
        return pool
    value = {"left": lambda f: -f.right, "right": lambda f: f.right, "front": lambda f: -f.forward,
             "back": lambda f: f.forward}[place]
    ranked = sorted(pool, key=value, reverse=True)
    return [f for f in ranked if value(ranked[0]) - value(f) < PLACE_MARGIN]


def _attributes(picked: ObjectFacts, pool: Sequence[ObjectFacts]) -> dict:
    """The words that tell `picked` from the rest of `pool`: its colour if no other has it, else its place."""
    others = [f for f in pool if f.object_id != picked.object_id]
    if all(f.color != picked.color for f in others):
        return {"colors": (picked.color,)}
    for place in ("left", "right", "middle", "front", "back"):
        if _by_place(place, list(pool)) == [picked]:
            return {"places": (place,)}
    for size in ("big", "small"):
        if _by_size(size, list(pool)) == [picked]:
            return {"size": size}
    return {}


def _labels(pool: Sequence[ObjectFacts]) -> tuple[Candidate, ...]:
    """Each object of `pool` (left to right) with the words that tell it apart; by order when nothing does."""
    labels = []
    for i, f in enumerate(pool):
        attributes = _attributes(f, pool)
        ordinal = i if i in ORDINAL_INDEX.values() or i < len(pool) - 1 else -1  # past "fifth": "the last"
        labels.append(Candidate(f.object_id, Description(None, **attributes) if attributes else
                                Description(None, ordinal=ordinal)))
    return tuple(labels)


def _adjectives(label: Description) -> str:
    """"red " for a colour label, "" otherwise (for "I see a red mug and a blue mug")."""
    return "".join(f"{c} " for c in label.colors) + (f"{label.size} " if label.size else "")


def _choices(candidates: Sequence[Candidate]) -> str:
    phrases = [c.label.phrase() for c in candidates]
    return phrases[0] if len(phrases) == 1 else ", ".join(phrases[:-1]) + " or " + phrases[-1]


def _listing(items: Sequence[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _article(phrase: str) -> str:
    return ("an " if phrase[:1] in "aeiou" else "a ") + phrase


_NUMBERS = {2: "two", 3: "three", 4: "four", 5: "five"}


def _count(n: int, kind: str) -> str:
    if n == 1:
        return _article(kind)
    plural = kind + ("es" if kind.endswith(("s", "x", "sh", "ch")) else "s")
    return f"{_NUMBERS.get(n, str(n))} {plural}"


__all__ = ["Candidate", "Clarification", "ObjectFacts", "Referent", "SceneFacts", "answer", "resolve",
           "resolve_description", "scene_facts"]
