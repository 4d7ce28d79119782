"""Scoring a recognizer over the recordings: per-slot and full-instruction accuracy, rejection, timing.

Two views, because a grammar decoder both mishears and refuses:
- *decoded*: the transcript parsed as if accepted (what the decoder heard, before rejection);
- *accepted*: what `understand` would act on (after the confidence check); a decode in the confirm band
  is asked back instead: *confirmed* when the instruction asked about is the expected one, *asked wrong*
  when not (no wrong move: the user says no).
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass, replace

import numpy as np

from assistant.language.context import SceneContext
from assistant.language.errors import NotUnderstoodError
from assistant.language.parser import Parser
from assistant.speech.audio import read_wav
from assistant.speech.manifest import Recording
from assistant.speech.recognizer import Recognizer
from assistant.speech.understanding import Heard, understand


@dataclass(frozen=True)
class Outcome:
    recording: Recording
    heard: Heard
    decoded: tuple[str, str, str] | None  # (subject, reference, relation) parsed from the transcript
    audio_seconds: float = 0.0


@dataclass(frozen=True)
class Evaluation:
    outcomes: tuple[Outcome, ...]

    def _positives(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.recording.expected is not None]

    def _negatives(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.recording.expected is None]

    def slot_accuracy(self) -> dict[str, float]:
        """Fraction of positives whose decoded subject / reference / relation / all three are right."""
        positives = self._positives()
        counts = {"subject": 0, "reference": 0, "relation": 0, "full": 0}
        for o in positives:
            e = o.recording.expected
            want = (e.subject, e.reference, e.relation.value)
            got = o.decoded or (None, None, None)
            counts["subject"] += got[0] == want[0]
            counts["reference"] += got[1] == want[1]
            counts["relation"] += got[2] == want[2]
            counts["full"] += got == want
        return {k: v / max(len(positives), 1) for k, v in counts.items()}

    def accepted_rates(self) -> dict[str, float]:
        """Of positives: accepted and right, accepted but wrong, asked back right (confirmed) and wrong; of negatives:
        not acted on (rejected, asked back included) and asked back."""
        positives, negatives = self._positives(), self._negatives()

        def right(o: Outcome) -> bool:
            i, e = o.heard.instruction, o.recording.expected
            return i is not None and (i.subject, i.reference, i.relation) == (
                e.subject, e.reference, e.relation)

        def asked_right(o: Outcome) -> bool:
            u, e = o.heard.unsure, o.recording.expected
            return u is not None and (u.instruction.subject, u.instruction.reference, u.instruction.relation) == (
                e.subject, e.reference, e.relation)

        n = max(len(positives), 1)
        return {
            "accepted_correct": sum(right(o) for o in positives) / n,
            "accepted_wrong": sum(o.heard.ok and not right(o) for o in positives) / n,
            "confirmed": sum(asked_right(o) for o in positives) / n,
            "asked_wrong": sum(o.heard.unsure is not None and not asked_right(o) for o in positives) / n,
            "negatives_rejected": sum(not o.heard.ok for o in negatives) / max(len(negatives), 1),
            "negatives_asked": sum(o.heard.unsure is not None for o in negatives) / max(len(negatives), 1),
        }

    def negatives_rejected_by_set(self) -> dict[str, str]:
        """Rejected / total negatives per manifest set ("original": silence, noise, off-topic)."""
        groups: dict[str, list[Outcome]] = {}
        for o in self._negatives():
            groups.setdefault(o.recording.subset or "original", []).append(o)
        return {name: f"{sum(not o.heard.ok for o in group)}/{len(group)}" for name, group in groups.items()}

    def false_accepts(self) -> dict[str, float]:
        """Negatives acted on, and per hour of negative audio (a microphone left on)."""
        negatives = self._negatives()
        hours = sum(o.audio_seconds for o in negatives) / 3600.0
        accepted = sum(o.heard.ok for o in negatives)
        return {"negative_audio_seconds": round(hours * 3600.0, 1), "false_accepts": accepted,
                "false_accepts_per_hour": round(accepted / hours, 2) if hours > 0 else 0.0}

    def timing(self) -> dict[str, float]:
        """Median real-time factor and end-of-speech latency (decode + parse) over decoded files."""
        decoded = [o.heard for o in self.outcomes if o.heard.recognition is not None]
        return {
            "median_rtf": statistics.median(h.recognition.real_time_factor for h in decoded),
            "median_latency_s": statistics.median(h.seconds for h in decoded),
            "max_latency_s": max(h.seconds for h in decoded),
        }

    def summary(self) -> dict[str, object]:
        return {
            "files": len(self.outcomes),
            "positives": len(self._positives()),
            "negatives": len(self._negatives()),
            **{f"{k}_accuracy": round(v, 4) for k, v in self.slot_accuracy().items()},
            **{k: round(v, 4) for k, v in self.accepted_rates().items()},
            "negatives_rejected_by_set": self.negatives_rejected_by_set(),
            **self.false_accepts(),
            **{k: round(v, 4) for k, v in self.timing().items()},
        }


def simulated_scene(index: int, recording: Recording, objects: list[str], table_size: int,
                    referring: bool = False) -> SceneContext:
    """The scene a recording is heard in: the robot holds the expected subject, and the expected
    reference stands among `table_size - 1` other objects drawn with `index` as the seed (a
    negative gets a drawn subject and table). What `assistant run --wav` and the study replays
    listen for (`assistant.pipeline.run.listening_context`); `referring`: with the words that tell
    look-alikes apart in the grammar, as a scene with two objects of one type is heard."""
    rng = np.random.default_rng(index)
    expected = recording.expected
    if expected is None:
        subject, *table = rng.choice(objects, table_size + 1, replace=False).tolist()
    else:
        subject = expected.subject
        others = [o for o in objects if o not in (expected.subject, expected.reference)]
        table = [expected.reference, *rng.choice(others, table_size - 1, replace=False).tolist()]
    return replace(SceneContext.restricted([subject], table), referring=referring)


def evaluate(recordings: list[Recording], recognizer: Recognizer, parser: Parser,
             table_size: int | None = None, referring: bool = False) -> Evaluation:
    """Run every recording through `understand` and parse its transcript for the decoded view.

    With `table_size`, each recording is heard in its `simulated_scene` (objects: the parser's).
    """
    outcomes = []
    objects = sorted(parser.vocabulary.objects)
    for index, recording in enumerate(recordings):
        context = simulated_scene(index, recording, objects, table_size, referring) if table_size else None
        audio = read_wav(recording.path)
        heard = understand(audio, recognizer, parser, context)
        decoded = None
        if heard.recognition is not None and heard.recognition.transcript:
            try:
                i = parser.parse(heard.recognition.transcript)
                decoded = (i.subject, i.reference, i.relation.value)
            except NotUnderstoodError:
                pass
        outcomes.append(Outcome(recording, heard, decoded, audio.seconds))
    return Evaluation(tuple(outcomes))
