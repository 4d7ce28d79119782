"""`assistant study make`: a scripted study like the paper's protocol, deterministic from a seed.

Protocol (Mees et al., ICRA 2020, Sec. V-D): each participant places a different subject
relative to a reference item put at a random spot, one of the six relations per trial, in their
own words. Here, for each trial:

* relation: every participant cycles through the six relations from an offset, shuffled, so each
  participant's counts and the study's totals differ by at most one between relations;
* subject (in the gripper): a nameable, graspable catalog object whose narrow side, as built in
  the simulator, fits the gripper (`gripper_width`, 8 cm for the Panda hand and the PR2);
* reference: a different nameable object that can take the subject for the relation: for
  "inside" a container whose free interior is larger than the subject's footprint, for "on top"
  a support whose top is larger than it (2 cm spare each way); any other object for the four
  directional relations;
* scene: the reference at a random spot and yaw, and 2-3 distractors that overlap neither the
  reference nor the free spot the relation needs next to it; that spot lies in the workspace
  (the region every viewpoint sees and the arm reaches), so each trial is feasible in principle;
* subject on the table (`--pick`, `MakeSettings.pick`): instead of being handed to the gripper,
  the subject (narrow side within the gripper's width less the clearance the open fingers need
  around it, `GraspSettings.clearance`: no mug or apple for the 8 cm hand) stands at a random spot
  and yaw in the workspace, clear of the reference, the free
  spot and the distractors by the same rule as the distractors (their circumscribed circles
  `SPARE` apart), at least half in view of the camera among the others (`SEEN_SHARE`, rendered:
  else it and the distractors are drawn again), and the scene holds nothing; a replay then picks
  it first (`assistant.pipeline.run.carry_out`). Its draw comes after the reference's and before the
  distractors', so the default study (no pick) draws exactly what it drew before;
* phrasing: a verb, optional fillers, an article, a synonym of each object and one of the
  relation's phrases, drawn from grammar/vocabulary.toml; each phrasing is parsed back and must
  give the trial's slots.

Directions follow the relation oracle's convention for the named viewpoints (camera looking along
+x): left = +y, right = -y, in front = -x, behind = +x.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from assistant.errors import UsageError
from assistant.language.grammar import Vocabulary
from assistant.language.parser import Parser
from assistant.motion.grasp import GraspSettings
from assistant.relation import Relation
from assistant.scene.catalog import CATALOG, GRAMMAR_OBJECTS
from assistant.scene.scene_file import PlacedObject, SceneSpec
from assistant.scene.camera import named_viewpoints
from assistant.scene.world import TABLE_HEIGHT, WORKSPACE, World
from assistant.study.study_file import Participant, Study, StudyTrial, Voice

VOICES = ("en-us", "en-us+m3", "en-us+f2", "en-us+m7", "en-us+f4", "en-us+m1",
          "en", "en-gb+m2", "en-gb+f3", "en-gb-x-rp+m5", "en+f1", "en-gb+m6")
"""English espeak-ng voices PocketSphinx's US model copes with (as in scripts/make_recordings.py)."""
SPEEDS = (140, 155, 170)
PITCHES = (35, 50, 65)
DIRECTIONS = {Relation.LEFT: (0.0, 1.0), Relation.RIGHT: (0.0, -1.0),
              Relation.IN_FRONT: (-1.0, 0.0), Relation.BEHIND: (1.0, 0.0)}
SPARE = 0.02
"""Metres of room left around the subject: in a container, on a support, and at the free spot."""
SEEN_SHARE = 0.5
"""Least share of a subject on the table the camera must see among the others (of what it sees of it alone):
the grasp is chosen from what the camera sees, and an object mostly hidden is "I cannot see the ring"."""
SUBJECT_DRAWS = 20
"""Draws of the subject's spot and the distractors before another reference is tried."""


@dataclass(frozen=True)
class MakeSettings:
    participants: int = 11
    trials: int = 20
    seed: int = 0
    gripper_width: float = 0.08
    distractors: tuple[int, int] = (2, 3)
    filler_probability: float = 0.25
    pick: bool = False
    """The subject starts on the table, to be picked (`subject_start` "table"), not in the gripper."""


def footprints(names: tuple[str, ...]) -> dict[str, tuple[float, float]]:
    """(x, y) extents of each object as the simulator builds it (meshes differ from nominal sizes)."""
    world = World()
    try:
        out = {}
        for i, name in enumerate(names):
            world.add_object(name, (0.3 + 0.12 * (i % 4), -0.25 + 0.12 * (i // 4)))
            extents = world.objects[name].extents
            out[name] = (float(extents[0]), float(extents[1]))
        return out
    finally:
        world.close()


def subjects_for(gripper_width: float) -> tuple[str, ...]:
    graspable = tuple(n for n in GRAMMAR_OBJECTS if CATALOG[n].graspable)
    sizes = footprints(graspable)
    return tuple(n for n in graspable if min(sizes[n]) <= gripper_width + 1e-6)


def _fits(inner: tuple[float, float], outer: tuple[float, float]) -> bool:
    a, b = sorted(inner)
    c, d = sorted(outer)
    return a + 2 * SPARE <= c and b + 2 * SPARE <= d


def _top(name: str) -> tuple[float, float]:
    """Usable top of a support (a round one: the inscribed square)."""
    t = CATALOG[name]
    x, y = t.size[0], t.size[1]
    return (x / math.sqrt(2), y / math.sqrt(2)) if t.shape == "cylinder" else (x, y)


def references_for(relation: Relation, subject: str, subject_size: tuple[float, float]) -> list[str]:
    others = [n for n in GRAMMAR_OBJECTS if n != subject]
    if relation is Relation.INSIDE:
        return [n for n in others if CATALOG[n].container and _fits(subject_size, CATALOG[n].interior_size[:2])]
    if relation is Relation.ON_TOP:
        return [n for n in others if CATALOG[n].support and _fits(subject_size, _top(n))]
    return others


def _radius(name: str) -> float:
    x, y = CATALOG[name].size[:2]
    return 0.5 * math.hypot(x, y)


def _inside_workspace(x: float, y: float, hx: float, hy: float) -> bool:
    (x_lo, x_hi), (y_lo, y_hi) = WORKSPACE
    return x_lo + hx <= x <= x_hi - hx and y_lo + hy <= y <= y_hi - hy


def _half_extents(name: str, yaw: float) -> tuple[float, float]:
    """Half extents (x, y) of the object's bounding box on the table at `yaw`."""
    sx, sy = CATALOG[name].size[:2]
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    return 0.5 * (c * sx + s * sy), 0.5 * (s * sx + c * sy)


def free_spot(relation: Relation, reference: PlacedObject, subject: str) -> tuple[float, float]:
    """Centre of the room a study scene keeps free for the subject: next to the reference, the subject's half width
    and `SPARE` past the reference's box for a directional relation; the reference's centre for inside and on top."""
    x, y = reference.position
    if relation not in DIRECTIONS:
        return (x, y)
    hx, hy = _half_extents(reference.name, reference.yaw)
    dx, dy = DIRECTIONS[relation]
    gap = abs(dx) * hx + abs(dy) * hy + 0.5 * max(CATALOG[subject].size[:2]) + SPARE
    return (x + dx * gap, y + dy * gap)


def _scene(rng: random.Random, relation: Relation, subject: str, reference: str,
           settings: MakeSettings, view: SubjectView | None = None) -> SceneSpec | None:
    """The reference at a random spot with room for the relation, with `settings.pick` the subject at a free
    spot, plus distractors that leave that room free.

    With `view` (pick), the subject and the distractors are drawn again while the camera sees less than
    `SEEN_SHARE` of the subject, up to `SUBJECT_DRAWS` times.

    None when 200 random spots give no room (a large reference and a relation towards a near edge), or, with
    `pick`, no spot is left for the subject or it stays hidden: the caller then picks another reference.
    """
    r_sub = 0.5 * max(CATALOG[subject].size[:2])
    for _ in range(200):
        x, y, yaw = rng.uniform(*WORKSPACE[0]), rng.uniform(*WORKSPACE[1]), rng.uniform(-0.4, 0.4)
        hx, hy = _half_extents(reference, yaw)
        if not _inside_workspace(x, y, hx, hy):
            continue
        spot = free_spot(relation, PlacedObject(reference, (x, y), yaw), subject)
        if relation in DIRECTIONS and not _inside_workspace(*spot, r_sub, r_sub):
            continue
        break
    else:
        return None
    r_ref = math.hypot(hx, hy)
    placed_reference = PlacedObject(reference, (x, y), yaw, color=rng.choice(CATALOG[reference].colors))
    viewpoint = named_viewpoints(TABLE_HEIGHT)["oblique"]
    for _ in range(SUBJECT_DRAWS if settings.pick else 1):
        objects = [placed_reference]
        taken = [((x, y), r_ref), (spot, r_sub + SPARE)]
        if settings.pick:
            standing = _subject_on_table(rng, subject, taken)
            if standing is None:
                return None
            objects.append(standing)
            taken.append((standing.position, _radius(subject)))
        pool = [n for n in GRAMMAR_OBJECTS if n not in (subject, reference)]
        wanted = rng.randint(*settings.distractors)
        fixed = len(objects)  # the reference (and the subject standing on the table)
        for name in rng.sample(pool, len(pool)):
            if len(objects) - fixed >= wanted:
                break
            r = _radius(name)
            for _ in range(60):
                p = (rng.uniform(*WORKSPACE[0]), rng.uniform(*WORKSPACE[1]))
                if _inside_workspace(*p, r * 0.5, r * 0.5) and all(math.dist(p, q) >= r + rq + SPARE for q, rq in taken):
                    objects.append(PlacedObject(name, p, rng.uniform(-math.pi, math.pi),
                                                color=rng.choice(CATALOG[name].colors)))
                    taken.append((p, r))
                    break
        if view is None or view.seen_share(objects, subject, viewpoint) >= SEEN_SHARE:
            break
    else:  # the subject hidden behind the others every time
        return None
    return SceneSpec(objects=tuple(objects), viewpoint=viewpoint, tablecloth=rng.choice(("white", "oak")),
                     held=None if settings.pick else subject)


class SubjectView:
    """One simulated world in which study scenes are set up unsettled and rendered from their viewpoint, to tell
    how much of a subject standing among them the camera sees (`study make --pick`). Close it when done."""

    def __init__(self) -> None:
        self.world = World()

    def seen_share(self, objects: list[PlacedObject], subject: str, viewpoint) -> float:
        """The share of the subject's pixels alone in view that stay in view among `objects` (it is one of them)."""
        world = self.world
        try:
            for obj in objects:
                world.add_object(obj.name, obj.position, obj.yaw, object_id=obj.key)
            body = world.objects[subject].body
            seen = int((world.render(viewpoint).segmentation == body).sum())
            for obj in objects:
                if obj.key != subject:
                    world.remove_object(obj.key)
            alone = int((world.render(viewpoint).segmentation == body).sum())
        finally:
            for key in list(world.objects):
                world.remove_object(key)
        return seen / alone if alone else 0.0

    def close(self) -> None:
        self.world.close()


def _subject_on_table(rng: random.Random, subject: str, taken: list[tuple[tuple[float, float], float]],
                      tries: int = 200) -> PlacedObject | None:
    """The subject at a random spot and yaw: its footprint inside the workspace (seen by every viewpoint, in the
    arm's reach), its circle `SPARE` clear of every taken one (the reference, the relation's free spot).

    None when `tries` spots give no room: the caller then picks another reference.
    """
    r = _radius(subject)
    for _ in range(tries):
        p, yaw = (rng.uniform(*WORKSPACE[0]), rng.uniform(*WORKSPACE[1])), rng.uniform(-math.pi, math.pi)
        if _inside_workspace(*p, *_half_extents(subject, yaw)) and all(math.dist(p, q) >= r + rq + SPARE
                                                                         for q, rq in taken):
            return PlacedObject(subject, p, yaw, color=rng.choice(CATALOG[subject].colors))
    return None


def phrasing(rng: random.Random, vocabulary: Vocabulary, subject: str, relation: Relation, reference: str,
             filler_probability: float) -> str:
    """One way a participant might say it, from the grammar's verbs, fillers, synonyms and relation phrases."""
    def article(word: str) -> str:
        if rng.random() < 0.85:
            return "the"
        return "an" if word[0] in "aeiou" else "a"

    words = [rng.choice(slot) for slot in vocabulary.fillers_before if rng.random() < filler_probability]
    words.append(rng.choice(vocabulary.verbs))
    subject_word = rng.choice(vocabulary.objects[subject])
    reference_word = rng.choice(vocabulary.objects[reference])
    words += [article(subject_word), subject_word, rng.choice(vocabulary.relations[relation]),
              article(reference_word), reference_word]
    words += [rng.choice(slot) for slot in vocabulary.fillers_after if rng.random() < filler_probability]
    return " ".join(words)


def make_study(settings: MakeSettings, vocabulary: Vocabulary, command: str = "") -> Study:
    if settings.participants < 1 or settings.trials < 1:
        raise UsageError("--participants and --trials must be at least 1")
    rng = random.Random(settings.seed)
    parser = Parser(vocabulary)
    # a subject on the table must also leave the open fingers their clearance to come down around it (the grasp's
    # rule, `assistant.motion.grasp`): an 8 cm mug fits an 8 cm hand that holds it, not one that picks it up
    width = settings.gripper_width - (GraspSettings().clearance if settings.pick else 0.0)
    subjects = subjects_for(width)
    if not subjects:
        raise UsageError(f"no nameable object fits a {settings.gripper_width * 100:.0f} cm gripper"
                         f"{' that picks it from the table' if settings.pick else ''}")
    sizes = footprints(subjects)
    view = SubjectView() if settings.pick else None
    try:
        participants = _participants(rng, settings, vocabulary, parser, subjects, sizes, view)
    finally:
        if view is not None:
            view.close()
    made_by = {"command": command, "seed": settings.seed, "participants": settings.participants,
               "trials": settings.trials, "gripper_width": settings.gripper_width}
    if settings.pick:  # absent otherwise: the default study's file stays what it was
        made_by["subject_start"] = "table"
    return Study(tuple(participants), made_by, subject_start="table" if settings.pick else "gripper")


def _participants(rng: random.Random, settings: MakeSettings, vocabulary: Vocabulary, parser: Parser,
                  subjects: tuple[str, ...], sizes: dict[str, tuple[float, float]],
                  view: SubjectView | None) -> list[Participant]:
    relations = list(Relation)
    participants = []
    for p in range(settings.participants):
        order = [relations[(p * settings.trials + i) % len(relations)] for i in range(settings.trials)]
        rng.shuffle(order)
        voice = Voice(rng.choice(VOICES), rng.choice(SPEEDS), rng.choice(PITCHES))
        trials = []
        for index, relation in enumerate(order):
            while True:
                subject = rng.choice(subjects)
                references = references_for(relation, subject, sizes[subject])
                if references:
                    break
            while True:
                reference = rng.choice(references)
                scene = _scene(rng, relation, subject, reference, settings, view)
                if scene is not None:
                    break
                references.remove(reference)
                if not references:  # pragma: no cover (small references always fit)
                    raise UsageError(f"no reference leaves room {relation.phrase} it for the {subject}")
            for _ in range(50):
                text = phrasing(rng, vocabulary, subject, relation, reference, settings.filler_probability)
                parsed = parser.parse(text)
                if (parsed.subject, parsed.reference, parsed.relation) == (subject, reference, relation):
                    break
            else:  # pragma: no cover
                raise UsageError(f"the grammar cannot phrase {subject} {relation.value} {reference}")
            trials.append(StudyTrial(index, rng.randrange(2**31), relation, subject, reference, text, scene))
        participants.append(Participant(f"P{p + 1:02d}", tuple(trials), voice))
    return participants
