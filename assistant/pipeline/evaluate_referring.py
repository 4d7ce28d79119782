"""Which mug, measured: referent accuracy, questions asked and wrong moves over scenes with look-alikes.

Each case is a generated scene with two or three objects of one type (the *target type*: mugs,
bowls, cans, boxes...), each instance in a colour of its own basic colour term (jittered), some at
another size, spread over the workspace, beside a *landmark* of another type and perhaps one more
object; a random tablecloth and room light, the oblique camera. A fresh seed per case.

For every instance, instructions are written the way a person would describe it, from the
simulator's ground truth (the colour term it was painted in, its true size and position):

* `unique`: words that fit exactly that instance: its colour ("the red mug"); its place ("the
  leftmost mug", "the mug in front", "the middle mug") when it is at least `TRUE_MARGIN` further
  that way than the next; its size ("the bigger mug") when its volume is `TRUE_SIZE_RATIO` times
  the next; its neighbour ("the mug next to the plate") when the relation oracle says it stands
  beside the landmark within the oracle's near gap and every other instance is `TRUE_MARGIN`
  farther from it.
* `ambiguous`: the type alone ("the mug"): several fit, and a question is the only right answer.
* `no_fit`: a colour no instance has ("the purple mug"): a question or a refusal, never a guess.

The target type is the reference ("put the ball left of the red mug", the subject in the
gripper) or, for a type the gripper can pick, the subject ("put the red mug left of the plate").
With `speech="audio"` each instruction is said by a synthesizer family (espeak-ng by default, or a festival
voice the speech settings were not tuned on) and heard by the recognizer (`--engine`) with the scene's grammar first
(`Listener`); a recognizer's own question ("the book or the brick?") counts as a question, a "please
repeat" as not understood (nothing moves either way). An instruction the recognizer is unsure of is
asked back ("Did you say ...?", counted as asked back); the simulated person answers truthfully in the
same voice, and what the recognizer hears in the answer decides (a "no" heard: not understood). The words are
resolved exactly as `assistant run` resolves them, from the camera frame and the
perceived scene (`assistant.pipeline.referring.resolve_slots`); the arm is not driven (how well
it then places is `eval placement`'s measure). A *wrong move* is an object chosen that was not
meant: any object at all for `ambiguous` and `no_fit`, another instance for `unique`.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from assistant.language.errors import NotUnderstoodError
from assistant.language.grammar import load_vocabulary
from assistant.language.parser import Parser
from assistant.perception.color_names import FOCAL_COLORS
from assistant.perception.scene_model import CannotSeeError
from assistant.pipeline.referring import ClarificationNeeded, resolve_slots
from assistant.pipeline.scene_knowledge import scene_model
from assistant.relation import DIRECTIONAL
from assistant.scene.camera import named_viewpoints
from assistant.scene.catalog import CATALOG
from assistant.scene.geometry import polygon_gap
from assistant.scene.relations import OracleConfig, ViewerFrame, judge
from assistant.scene.scene_file import PlacedObject, SceneSpec, footprint_half_extents
from assistant.scene.sensing import SensorSettings, sense, specular_bodies
from assistant.scene.surfaces import TABLECLOTHS, Lighting
from assistant.scene.world import TABLE_HEIGHT

TARGET_TYPES = ("mug", "bowl", "can", "bottle", "block", "cube", "ball", "box", "book", "apple", "sponge")
"""Types a table may hold two or three of."""
LANDMARK_TYPES = ("plate", "box", "book", "bowl")
HELD_SUBJECTS = ("ball", "cube", "duck", "apple")
"""What the gripper holds when the target type is the reference."""
SCALES = (1.0, 1.3)
"""Size factors an instance is drawn at (1.3: about twice the volume); types wider than `LARGE` are drawn at
0.77 or 1.0 instead, so that three of them fit on the table."""
LARGE = 0.12
TRUE_MARGIN = 0.06
"""Metres by which a described place or neighbour must hold in the ground truth (twice the resolver's margin)."""
TRUE_SIZE_RATIO = 1.6
"""Volume ratio that makes "the bigger one" true."""
DIRECTION_WORDS = ("left of", "right of", "in front of", "behind")
LAYOUT_AREA = ((0.28, 0.74), (-0.30, 0.30))
"""Where the look-alike scenes lay their objects out (x and y ranges, m): a little wider than the generator's
`assistant.scene.world.WORKSPACE`, to fit two or three objects of one type beside the others, still in view."""


@dataclass(frozen=True)
class Case:
    """One scene: its spec, the target type's instance ids with their colour term, the landmark, who is held."""

    seed: int
    spec: SceneSpec
    kind: str
    instances: dict[str, str]
    """Instance id -> the colour term it was painted in."""
    landmark: str
    slot: str
    """"reference" (the instances are the reference's type) or "subject" (they are picked)."""
    held: str | None


@dataclass
class Tally:
    instructions: int = 0
    correct: int = 0
    questions: int = 0
    wrong: int = 0
    not_understood: int = 0
    asked_back: int = 0
    """Instructions the recognizer was unsure of and asked back ("Did you say ...?"), whatever the answer."""

    def add(self, outcome: str, asked_back: bool = False) -> None:
        self.instructions += 1
        setattr(self, outcome, getattr(self, outcome) + 1)
        self.asked_back += asked_back

    def to_json(self, meant: bool = True) -> dict:
        """`meant`: the words fit one object, so accuracy means something (else a question is the right outcome)."""
        n = max(self.instructions, 1)
        return {"instructions": self.instructions, "referent_accuracy": round(self.correct / n, 4) if meant else None,
                "questions_per_instruction": round(self.questions / n, 4), "wrong_moves": self.wrong,
                "wrong_move_rate": round(self.wrong / n, 4), "not_understood": self.not_understood,
                "asked_back_per_instruction": round(self.asked_back / n, 4)}


@dataclass
class ReferringReport:
    scenes: int
    speech: str = "text"
    voice: str = "espeak"
    engine: str | None = None
    """The recognizer that heard the spoken instructions (None: typed)."""
    seconds: float = 0.0
    skipped: int = 0
    by_category: dict[str, Tally] = field(default_factory=lambda: defaultdict(Tally))
    by_attribute: dict[str, Tally] = field(default_factory=lambda: defaultdict(Tally))
    by_slot: dict[str, Tally] = field(default_factory=lambda: defaultdict(Tally))
    failures: list[dict] = field(default_factory=list)
    decode_seconds: list[float] = field(default_factory=list)
    """Per spoken instruction, the end-of-speech latency (checks, decode, parse)."""

    def to_json(self) -> dict:
        total = Tally()
        for tally in self.by_category.values():
            for name in ("instructions", "correct", "questions", "wrong", "not_understood", "asked_back"):
                setattr(total, name, getattr(total, name) + getattr(tally, name))
        def meant(key: str) -> bool:
            return key.startswith("unique")

        spoken = f"synthesized speech ({self.voice}, {self.engine})"
        data = {"input": "typed text" if self.speech == "text" else spoken,
                "scenes": self.scenes, "skipped_scenes": self.skipped,
                "seconds": round(self.seconds, 1), "all": total.to_json(meant=False),
                "by_category": {k: v.to_json(meant(k)) for k, v in sorted(self.by_category.items())},
                "by_attribute": {k: v.to_json(meant(k)) for k, v in sorted(self.by_attribute.items())},
                "by_slot": {k: v.to_json(meant(k)) for k, v in sorted(self.by_slot.items())},
                "failures": self.failures[:30]}
        if self.decode_seconds:
            data["decode_seconds_median"] = round(float(np.median(self.decode_seconds)), 3)
        return data


def make_case(seed: int, draws: int = 5) -> Case | None:
    """The scene of case `seed` (None when no layout fits in `draws` draws)."""
    for draw in range(draws):
        case = _draw_case(seed, np.random.default_rng([10_000 + seed, draw]))
        if case is not None:
            return case
    return None


def _draw_case(seed: int, rng: np.random.Generator) -> Case | None:
    kind = TARGET_TYPES[rng.integers(len(TARGET_TYPES))]
    landmark = str(rng.choice([t for t in LANDMARK_TYPES if t != kind]))
    count = int(rng.integers(2, 4))
    terms = [str(t) for t in rng.permutation(list(FOCAL_COLORS))[:count]]
    objects: list[PlacedObject] = []
    for i, term in enumerate(terms):
        scales = SCALES if max(CATALOG[kind].size[:2]) <= LARGE else tuple(f / SCALES[1] for f in SCALES)
        scale = float(rng.choice(scales)) if CATALOG[kind].shape != "mesh" else 1.0
        color = np.clip(np.array(FOCAL_COLORS[term]) / 255 * rng.uniform(0.9, 1.05) + rng.uniform(-0.03, 0.03, 3), 0, 1)
        objects.append(PlacedObject(kind, (0.0, 0.0), float(rng.uniform(-math.pi, math.pi)),
                                    (*map(float, color), 1.0), scale=None if scale == 1.0 else (scale,) * 3,
                                    id=f"{kind.replace(' ', '_')}_{i + 1}"))
    objects.append(PlacedObject(landmark, (0.0, 0.0), float(rng.uniform(-math.pi, math.pi))))
    extra = [t for t in ("duck", "teddy bear", "bunny", "ring", "sponge", "apple") if t not in (kind, landmark)]
    if rng.random() < 0.5:
        objects.append(PlacedObject(str(rng.choice(extra)), (0.0, 0.0), float(rng.uniform(-math.pi, math.pi))))
    placed = _layout(objects, rng)
    if placed is None:
        return None
    graspable = CATALOG[kind].graspable
    slot = "subject" if graspable and rng.random() < 0.5 else "reference"
    held = None
    if slot == "reference":
        on_table = {o.name for o in placed}
        held = str(rng.choice([s for s in HELD_SUBJECTS if s not in on_table]))
    spec = SceneSpec(tuple(placed), named_viewpoints(TABLE_HEIGHT)["oblique"],
                     tablecloth=list(TABLECLOTHS)[rng.integers(len(TABLECLOTHS))], lighting=Lighting.random(rng))
    return Case(seed, spec, kind, {o.id: t for o, t in zip(placed, terms)}, landmark, slot, held)


def _layout(objects: list[PlacedObject], rng: np.random.Generator) -> list[PlacedObject] | None:
    """Positions for every object, footprints 3 cm apart, inside the workspace; None if none found."""
    from dataclasses import replace

    for _ in range(40):
        placed: list[PlacedObject] = []
        for obj in objects:
            for _ in range(40):
                hx, hy, _h = footprint_half_extents(obj)
                r = max(hx, hy)
                (x0, x1), (y0, y1) = LAYOUT_AREA
                if x0 + r >= x1 - r or y0 + r >= y1 - r:
                    return None
                xy = (float(rng.uniform(x0 + r, x1 - r)), float(rng.uniform(y0 + r, y1 - r)))
                if all(math.dist(xy, p.position) > r + max(footprint_half_extents(p)[:2]) + 0.03 for p in placed):
                    placed.append(replace(obj, position=xy))
                    break
            else:
                break
        if len(placed) == len(objects):
            return placed
    return None


def instructions_for(case: Case, world, viewer: ViewerFrame, rng: np.random.Generator) -> list[dict]:
    """The instructions of one case: text, category, attribute and the instance meant (None: none may be chosen)."""
    kind = case.kind
    ids = list(case.instances)
    centres = {i: np.asarray(world.pose(i)[0][:2]) for i in ids}
    along = {"left": lambda i: -centres[i] @ viewer.right, "right": lambda i: centres[i] @ viewer.right,
             "front": lambda i: -centres[i] @ viewer.forward, "back": lambda i: centres[i] @ viewer.forward}
    volume = {i: float(np.prod(world.objects[i].extents)) for i in ids}
    out = []

    def say(words: str, category: str, attribute: str, meant: str | None) -> None:
        relation = DIRECTION_WORDS[rng.integers(len(DIRECTION_WORDS))]
        if case.slot == "reference":
            text = f"put the {case.held} {relation} {words}"
        else:
            text = f"put {words} {relation} the {case.landmark}"
        out.append({"text": text, "category": category, "attribute": attribute, "meant": meant})

    for i in ids:
        say(f"the {case.instances[i]} {kind}", "unique", "color", i)
    for place, value in along.items():
        ranked = sorted(ids, key=value, reverse=True)
        if value(ranked[0]) - value(ranked[1]) >= TRUE_MARGIN:
            words = {"left": ["the leftmost {k}", "the {k} on the left"], "right": ["the rightmost {k}", "the {k} on the right"],
                     "front": ["the {k} in front", "the front {k}"], "back": ["the {k} at the back", "the back {k}"]}[place]
            say(words[rng.integers(2)].format(k=kind), "unique", "place", ranked[0])
    if len(ids) == 3:
        ranked = sorted(ids, key=along["right"])
        if min(along["right"](ranked[1]) - along["right"](ranked[0]),
               along["right"](ranked[2]) - along["right"](ranked[1])) >= TRUE_MARGIN:
            say(f"the {kind} in the middle", "unique", "place", ranked[1])
    for size, words in (("big", ("bigger", "big", "largest")), ("small", ("smaller", "small", "little"))):
        ranked = sorted(ids, key=lambda i: volume[i], reverse=size == "big")
        a, b = volume[ranked[0]], volume[ranked[1]]
        if max(a, b) / min(a, b) >= TRUE_SIZE_RATIO:
            say(f"the {words[rng.integers(3)]} {kind}", "unique", "size", ranked[0])
    near_gap = OracleConfig().near_gap
    landmark = world.geometry(case.landmark)
    gaps = {i: polygon_gap(world.geometry(i).footprint(), landmark.footprint()) for i in ids}
    beside = [i for i in ids if gaps[i] <= near_gap - 0.02
              and any(judge(world.geometry(i), landmark, viewer).holds(r) for r in DIRECTIONAL)]
    if len(beside) == 1 and all(gaps[j] >= gaps[beside[0]] + TRUE_MARGIN for j in ids if j != beside[0]) \
            and case.slot == "reference":
        say(f"the {kind} next to the {case.landmark}", "unique", "neighbour", beside[0])
    say(f"the {kind}", "ambiguous", "bare", None)
    absent = [t for t in FOCAL_COLORS if t not in case.instances.values()]
    say(f"the {absent[rng.integers(len(absent))]} {kind}", "no_fit", "color", None)
    return out


class Listener:
    """Spoken instructions: a synthesizer family says the text (`assistant.speech.synthesis`), PocketSphinx hears
    it with the scene's grammar (the objects on the table and the subject), and the parser reads the transcript."""

    def __init__(self, folder: Path, engine: str = "auto", family: str = "espeak") -> None:
        from assistant.speech.engines import make_recognizer
        from assistant.speech.synthesis import check_tools

        check_tools(family)
        self.vocabulary = load_vocabulary()
        self.recognizer = make_recognizer(engine, self.vocabulary)
        self.folder = folder
        self.family = family
        self.count = 0

    def _say(self, text: str):
        from assistant.speech.audio import read_wav
        from assistant.speech.synthesis import DEFAULT_VOICE, synthesize

        self.count += 1
        wav = synthesize(text, DEFAULT_VOICE, DEFAULT_VOICE.speed, self.folder / f"{self.count:05d}.wav", self.family)
        audio = read_wav(wav)
        wav.unlink(missing_ok=True)
        return audio

    def hear(self, text: str, parser: Parser, case: Case):
        """The instruction heard, or the NotUnderstoodError (an AmbiguousSpeechError is the recognizer's question)."""
        from dataclasses import replace

        from assistant.language.context import SceneContext
        from assistant.speech.understanding import understand

        on_table = sorted({o.name for o in case.spec.objects})
        # the held subject, or one to pick: a graspable object on the table (as study replays listen)
        subjects = [case.held] if case.held else [n for n in on_table if CATALOG[n].graspable]
        return understand(self._say(text), self.recognizer, parser,
                          replace(SceneContext.restricted(subjects, on_table), referring=True))

    def answer(self, meant: bool, parser: Parser) -> bool:
        """Say "yes" (`meant`) or "no" to "Did you say ...?"; whether the recognizer heard a yes."""
        from assistant.language.context import SceneContext
        from assistant.speech.understanding import ANSWER_LIMITS, understand

        reply = understand(self._say("yes" if meant else "no"), self.recognizer, parser, SceneContext(answers=True),
                           ANSWER_LIMITS)
        return reply.recognition is not None and parser.control(reply.recognition.transcript) == "yes"


def evaluate_referring(scenes: int, first_scene: int = 0, sensor: SensorSettings = SensorSettings(),
                       progress: bool = False, speech: str = "text", voice: str = "espeak",
                       engine: str = "auto") -> ReferringReport:
    """Run the cases `first_scene` .. `first_scene + scenes - 1` (see the module docstring); `speech` "audio"
    says each instruction in the synthesizer family `voice` and hears it with `engine` (`Listener`)."""
    import tempfile

    from tqdm import tqdm

    parser = Parser(load_vocabulary())
    report = ReferringReport(scenes, speech=speech, voice=voice)
    folder = tempfile.TemporaryDirectory(prefix="assistant-referring-")
    listener = Listener(Path(folder.name), engine=engine, family=voice) if speech == "audio" else None
    report.engine = listener.recognizer.name if listener is not None else None
    start = time.perf_counter()
    for seed in tqdm(range(first_scene, first_scene + scenes), disable=not progress, desc="scenes"):
        case = make_case(seed)
        if case is None:
            report.skipped += 1
            continue
        with case.spec.build() as world:
            moved = any(math.dist(world.pose(o.key)[0][:2], o.position) > 0.03 or world.pose(o.key)[1][2, 2] < 0.7
                        for o in case.spec.objects)
            if moved:  # physics pushed something over: the ground truth would no longer be what was drawn
                report.skipped += 1
                continue
            truth = world.render(case.spec.viewpoint)
            observation = sense(truth, sensor, seed, specular_bodies(world))
            scene = scene_model(world, observation, "perceived")
            viewer = ViewerFrame.from_camera_pose(truth.world_T_camera)
            rng = np.random.default_rng(20_000 + seed)
            for item in instructions_for(case, world, viewer, rng):
                outcome, got, asked_back = _judge_one(parser, item, case, scene, observation, listener,
                                                      report.decode_seconds)
                for tally in (report.by_category[item["category"]],
                              report.by_attribute[f"{item['category']}:{item['attribute']}"],
                              report.by_slot[f"{item['category']}:{case.slot}"]):
                    tally.add(outcome, asked_back)
                if outcome != "correct" and not (outcome == "questions" and item["meant"] is None):
                    report.failures.append({"seed": seed, **item, "outcome": outcome, "got": got})
    report.seconds = time.perf_counter() - start
    folder.cleanup()
    return report


def _judge_one(parser: Parser, item: dict, case: Case, scene, observation, listener: Listener | None = None,
               latencies: list[float] | None = None) -> tuple[str, str | None, bool]:
    """"correct", "questions", "wrong" or "not_understood" (asked to repeat), what was chosen (or asked), and
    whether the recognizer asked the instruction back ("Did you say ...?")."""
    asked_back = False
    if listener is None:
        try:
            instruction = parser.parse(item["text"])
        except NotUnderstoodError as error:
            return "not_understood", str(error), asked_back
    else:
        from assistant.speech.errors import AmbiguousSpeechError

        heard = listener.hear(item["text"], parser, case)
        if latencies is not None:
            latencies.append(heard.seconds)
        if isinstance(heard.error, AmbiguousSpeechError):
            return "questions", str(heard.error), asked_back
        instruction = heard.instruction
        if heard.unsure is not None:  # asked back: the person answers truthfully
            asked_back = True
            instruction = heard.unsure.instruction
            if not listener.answer(_same_words(instruction, parser.parse(item["text"])), parser):
                return "not_understood", f"{heard.error}; the answer was not heard as yes", asked_back
        elif heard.error is not None:
            return "not_understood", str(heard.error), asked_back
    try:
        subject, reference = resolve_slots(instruction, scene, observation, held=case.held,
                                           pick=case.slot == "subject")
    except ClarificationNeeded as error:
        return "questions", error.clarification.question, asked_back
    except CannotSeeError as error:  # a misheard object the camera does not show: refused, nothing moves
        return "not_understood", f"refused: {error} (heard {instruction.text!r})", asked_back
    chosen = reference if case.slot == "reference" else subject
    if item["meant"] is not None and chosen == item["meant"]:
        return "correct", chosen, asked_back
    return "wrong", f"{chosen} (heard {instruction.text!r})" if listener is not None else chosen, asked_back


def _same_words(asked, meant) -> bool:
    """Whether the instruction asked back is the one said: the same slots and the same descriptions."""
    return ((asked.subject, asked.reference, asked.relation, asked.subject_description, asked.reference_description)
            == (meant.subject, meant.reference, meant.relation, meant.subject_description, meant.reference_description))
