"""Leave-one-family-out evaluation: calibrate on some synthesizer families, report one never used.

Every check that refuses a decode (confidence against the phone loop, the inner pause, the
runner-up reading, the optional verification of the words against a flat phone loop) has a threshold, and a threshold chosen on the voices it is then scored on
says how well it fits them, not how it does for a stranger. So the corpus (recordings/voices/,
`scripts/make_voice_corpus.py`) is decoded once with every check measured and none applied; the
thresholds are then chosen on all families but the held-out one (`calibrate`), and the held-out
family is scored under them (`decide`, the same `rejection_reason` the recognizer applies).
"""

from __future__ import annotations

import itertools
import math
from functools import lru_cache
from dataclasses import dataclass, replace

from assistant.language.errors import NotUnderstoodError
from assistant.language.parser import Parser
from assistant.speech.evaluation import Evaluation, Outcome
from assistant.speech.thresholds import Thresholds, in_confirm_band, rejection_reason

CONFIDENCES = tuple(round(0.7 + 0.01 * i, 2) for i in range(30))
"""PocketSphinx's confidence (the grammar path against the phone loop) over the range where it separates."""
WHISPER_CONFIDENCES = tuple(round(0.02 * i, 2) for i in range(1, 50))
"""Whisper's confidence (the grammar path against its free choice, per word) spreads over all of (0, 1)."""
INNER_PAUSES = (0.5, 0.8, 1.0, 1.2, 1.5, 2.0, math.inf)
RUNNER_UP_MARGINS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.75, 1.0)
"""PocketSphinx's runner-up margin: the heard reading's score over the runner-up decode's, per 10 ms frame (0: off)."""
WHISPER_RUNNER_UP_MARGINS = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0)
"""Whisper's runner-up margin: the heard object word's log-probability, from where its spelling and the closest
other scene object's part, over that object's token there, in nats (0: off)."""
SPEECH_MARGINS = (-math.inf, *(round(-2.0 + 0.1 * i, 1) for i in range(21)))
"""Utterance verification against the flat phone loop, per frame (-inf: off)."""
OBJECT_MARGINS = (-math.inf, *(round(-4.0 + 0.5 * i, 1) for i in range(9)))
"""Object-word verification against the flat phone loop, per frame (-inf: off)."""
WHISPER_OBJECT_MARGINS = (-math.inf, -12.0, -10.0, -8.0, -6.0, -5.0, -4.0, -3.0, -2.0, -1.0)
"""Whisper's object-word check: the word's log-probability against Whisper's free choice (-inf: off)."""
VERIFYING = {"min_speech_margin": -1e9, "min_object_margin": -1e9}
"""Recognizer settings that measure both verifications on whatever the other checks would accept."""
MEASURING = Thresholds(min_confidence=CONFIDENCES[0], max_inner_pause_seconds=math.inf, min_runner_up_margin=1e-9)
"""Decode with every check measured and none refusing that any threshold of the grid would accept (the
runner-up decodes are skipped below the lowest confidence of the grid; a margin of 0 would skip them all)."""
MAX_WRONG = 0.01  # accepted-and-wrong share of the calibration positives allowed
WRONG_COST = 5
"""How many instructions acted on rightly one wrong move costs, when thresholds are compared: a wrong move is
undone by hand, a refusal or a question costs the user a repeat or a word."""
QUESTION_BUDGET = 0.025
"""The share of the calibration instructions the runner-up question may turn from acted on into "which one?"
(the widest margin within it is chosen): the question names the two objects, so the answer is one word, and the
margin a mishearing needs is not one a few clean calibration families can show."""
MIN_NEGATIVES_REFUSED = 1.0  # share of the calibration negatives that must be refused
MIN_NEGATIVES_REFUSED_OUTRIGHT = 0.95
"""Share of the calibration negatives the confirm band must still refuse without asking back (a question
to an off-topic remark is no wrong move, the user says no, but a question after every remark is a nuisance)."""


@dataclass(frozen=True)
class Decision:
    """What the assistant does with one recording under some thresholds."""

    accepted: bool
    right: bool  # accepted and the instruction is the expected one
    ambiguous: bool  # refused because the runner-up reading names another object
    asked: bool = False  # not acted on but asked back: in the confirm band, parses to an instruction
    asked_right: bool = False  # asked back, and the instruction asked about is the expected one


@lru_cache(maxsize=4096)
def _parsed(parser: Parser, transcript: str) -> tuple[str, str, object] | None:
    try:
        i = parser.parse(transcript)
    except NotUnderstoodError:
        return None
    return i.subject, i.reference, i.relation


def decide(outcome: Outcome, thresholds: Thresholds, parser: Parser) -> Decision:
    """Re-decide a recorded (measuring) decode under `thresholds`."""
    r = outcome.heard.recognition
    if r is None or not r.transcript:
        return Decision(False, False, False)
    reason = rejection_reason(r.confidence or 0.0, r.inner_pause_seconds, r.runner_up, r.transcript, thresholds,
                              r.speech_margin, r.object_checks)
    if reason is not None:
        if in_confirm_band(r.confidence or 0.0, r.inner_pause_seconds, r.runner_up, r.transcript, thresholds,
                           r.speech_margin, r.object_checks) and (parsed := _parsed(parser, r.transcript)):
            e = outcome.recording.expected
            return Decision(False, False, False, True, e is not None and parsed == (e.subject, e.reference, e.relation))
        ambiguous = (r.runner_up is not None and 0 < thresholds.min_runner_up_margin
                     and r.runner_up.margin < thresholds.min_runner_up_margin
                     and rejection_reason(r.confidence or 0.0, r.inner_pause_seconds, None, r.transcript,
                                          thresholds) is None)
        return Decision(False, False, ambiguous)
    parsed = _parsed(parser, r.transcript)
    if parsed is None:
        return Decision(False, False, False)
    e = outcome.recording.expected
    right = e is not None and parsed == (e.subject, e.reference, e.relation)
    return Decision(True, right, False)


def figures(outcomes: list[Outcome], thresholds: Thresholds, parser: Parser) -> dict[str, object]:
    """Accepted-and-right, accepted-and-wrong, refused (of them: ambiguous), negatives refused."""
    positives = [o for o in outcomes if o.recording.expected is not None]
    negatives = [o for o in outcomes if o.recording.expected is None]
    p = [decide(o, thresholds, parser) for o in positives]
    n = [decide(o, thresholds, parser) for o in negatives]
    accepted_right = sum(d.right for d in p)
    accepted_wrong = sum(d.accepted and not d.right for d in p)
    confirmed = sum(d.asked_right for d in p)
    asked_wrong = sum(d.asked and not d.asked_right for d in p)
    return {
        "positives": len(positives),
        "accepted_right": accepted_right,
        "accepted_wrong": accepted_wrong,
        "confirmed": confirmed,
        "asked_wrong": asked_wrong,
        "refused": len(p) - accepted_right - accepted_wrong - confirmed - asked_wrong,
        "refused_ambiguous": sum(d.ambiguous for d in p),
        "accepted_right_rate": round(accepted_right / max(len(p), 1), 4),
        "accepted_wrong_rate": round(accepted_wrong / max(len(p), 1), 4),
        "negatives": len(negatives),
        "negatives_refused": sum(not d.accepted for d in n),
        "negatives_refused_rate": round(sum(not d.accepted for d in n) / max(len(n), 1), 4),
        "negatives_accepted": [o.recording.text for o, d in zip(negatives, n) if d.accepted],
        "negatives_asked": sum(d.asked for d in n),
        "negatives_refused_outright_rate": round(sum(not d.accepted and not d.asked for d in n) / max(len(n), 1), 4),
    }


def calibrate_confirm(outcomes: list[Outcome], thresholds: Thresholds, parser: Parser,
                      confidences: tuple[float, ...] = CONFIDENCES) -> float:
    """The confirm band's floor: the lowest confidence of the grid (at most `thresholds.min_confidence`) at which
    every family of `outcomes` still refuses MIN_NEGATIVES_REFUSED_OUTRIGHT of its negatives without asking
    back. The band's other checks are `thresholds`' (min_confidence: no band)."""
    families = {o.recording.family for o in outcomes}
    best = thresholds.min_confidence
    for c in sorted((c for c in confidences if c < thresholds.min_confidence), reverse=True):
        band = replace(thresholds, confirm_confidence=c)
        if any(figures([o for o in outcomes if o.recording.family == f], band, parser)
               ["negatives_refused_outright_rate"] < MIN_NEGATIVES_REFUSED_OUTRIGHT for f in families):
            break
        best = c
    return best


def calibrate(outcomes: list[Outcome], parser: Parser, margins: tuple[float, ...] = RUNNER_UP_MARGINS,
              speech_margins: tuple[float, ...] = (-math.inf,),
              object_margins: tuple[float, ...] = (-math.inf,),
              confidences: tuple[float, ...] = CONFIDENCES) -> Thresholds:
    """The thresholds that accept the most calibration instructions rightly, less WRONG_COST for each one
    accepted wrongly, while refusing every calibration negative and accepting at most MAX_WRONG of the
    instructions wrongly (ties: the stricter thresholds); with no such thresholds, the strictest of the grid.

    In two stages: the confidence and the verifications first, with the runner-up question off; then the
    runner-up margin on top of them, the widest that costs at most QUESTION_BUDGET of the instructions. The
    question guards against a confident mishearing of one object as another; it must not buy a lower
    confidence threshold, which would let through what it cannot see (a word outside the grammar forced onto
    the one object the robot holds, a remark that is no instruction).
    `margins`: the runner-up margins tried ((0.0,): the check off); `speech_margins`, `object_margins`: the
    phone-loop verification thresholds tried ((-inf,): off); `confidences`: the engine's grid."""
    first = _best(outcomes, parser, [Thresholds(c, pause, 0.0, speech, word, confirm_confidence=c)
                                     for c, pause, speech, word in itertools.product(
                                         confidences, INNER_PAUSES, speech_margins, object_margins)],
                  Thresholds(confidences[-1], INNER_PAUSES[0], 0.0, speech_margins[-1], object_margins[-1]))
    positives = sum(o.recording.expected is not None for o in outcomes)
    return _best(outcomes, parser, [replace(first, min_runner_up_margin=margin) for margin in margins], first,
                 slack=QUESTION_BUDGET * positives)


def _best(outcomes: list[Outcome], parser: Parser, grid: list[Thresholds], fallback: Thresholds,
          slack: float = 0.0) -> Thresholds:
    """The strictest thresholds of `grid` whose value (instructions acted on rightly, less WRONG_COST for each
    wrong one) lies within `slack` of the best value (no confirm band: acting decides). Only thresholds that
    refuse every negative and act wrongly on at most MAX_WRONG count; none: `fallback`."""
    scored = []
    for t in grid:
        f = figures(outcomes, t, parser)
        if f["accepted_wrong_rate"] > MAX_WRONG or f["negatives_refused_rate"] < MIN_NEGATIVES_REFUSED:
            continue
        value = f["accepted_right"] - WRONG_COST * f["accepted_wrong"]
        strictness = (-f["accepted_wrong"], t.min_confidence, -t.max_inner_pause_seconds, t.min_runner_up_margin,
                      t.min_speech_margin, t.min_object_margin)
        scored.append((value, strictness, t))
    if not scored:
        return fallback
    floor = max(value for value, _, _ in scored) - slack
    return max((s for s in scored if s[0] >= floor), key=lambda s: (s[1], s[0]))[2]


def shipped(outcomes: list[Outcome], parser: Parser, thresholds: Thresholds = Thresholds(),
            margins: tuple[float, ...] = (0.0,), speech_margins: tuple[float, ...] = (-math.inf,),
            object_margins: tuple[float, ...] = (-math.inf,),
            confidences: tuple[float, ...] = CONFIDENCES) -> dict[str, object]:
    """Each family under the shipped thresholds (in-family: they were chosen on all of them); the thresholds
    `calibrate` and `calibrate_confirm` choose on every family with instructions (how a default is chosen);
    the confirm band's floor `calibrate_confirm` chooses for the shipped thresholds."""
    families = sorted({o.recording.family or "?" for o in outcomes})
    calibration = [o for o in outcomes if o.recording.family in calibration_families(outcomes)]
    chosen = calibrate(calibration, parser, margins, speech_margins, object_margins, confidences)
    chosen = replace(chosen, confirm_confidence=calibrate_confirm(calibration, chosen, parser, confidences))
    return {"thresholds": _described(thresholds),
            "confirm_confidence_calibrated": calibrate_confirm(calibration, thresholds, parser, confidences),
            "calibrated_on_all": _described(chosen),
            "per_family": {f: figures([o for o in outcomes if (o.recording.family or "?") == f], thresholds, parser)
                           for f in families}}


def timing(outcomes: list[Outcome]) -> dict[str, float]:
    """RTF and end-of-speech-to-decision latency, every check (runner-up decodes included) run."""
    return {k: round(v, 4) for k, v in Evaluation(tuple(outcomes)).timing().items()}


def false_accepts(outcomes: list[Outcome], thresholds: Thresholds, parser: Parser) -> dict[str, float]:
    """Negatives acted on per hour of negative audio (a microphone left on beside a radio)."""
    negatives = [o for o in outcomes if o.recording.expected is None]
    hours = sum(o.audio_seconds for o in negatives) / 3600.0
    accepted = sum(decide(o, thresholds, parser).accepted for o in negatives)
    return {"negative_audio_seconds": round(hours * 3600.0, 1),
            "false_accepts_per_hour": round(accepted / hours, 2) if hours > 0 else 0.0}


def decoded_accuracy(outcomes: list[Outcome]) -> float:
    """Full-instruction accuracy of the decodes (before any refusal), over the positives."""
    return round(Evaluation(tuple(outcomes)).slot_accuracy()["full"], 4)


def decode_rows(outcomes: list[Outcome]) -> list[dict[str, object]]:
    """One row per file: what was decoded and measured (to re-decide without decoding again)."""
    rows = []
    for o in outcomes:
        r = o.heard.recognition
        rows.append({"file": o.recording.path.name, "family": o.recording.family, "text": o.recording.text,
                     "transcript": r.transcript if r else None, "confidence": r.confidence if r else None,
                     "inner_pause_seconds": r.inner_pause_seconds if r else None,
                     "runner_up": None if r is None or r.runner_up is None else vars(r.runner_up),
                     "speech_margin": r.speech_margin if r else None,
                     "object_checks": [vars(c) for c in r.object_checks] if r else [],
                     "refused_before_decoding": None if r else str(o.heard.error),
                     "seconds": round(o.heard.seconds, 4), "audio_seconds": round(o.audio_seconds, 3)})
    return rows


def calibration_families(outcomes: list[Outcome]) -> set[str]:
    """Families with instructions: a set of negatives only (real human speech) is only ever scored."""
    return {o.recording.family for o in outcomes if o.recording.expected is not None and o.recording.family}


def _finite(value: float) -> float | None:
    """A threshold for JSON: an infinite one (the check off) is null."""
    return None if math.isinf(value) else value


def _described(thresholds: Thresholds) -> dict[str, float | None]:
    """Thresholds for JSON (a check that is off: null)."""
    return {"min_confidence": thresholds.min_confidence,
            "max_inner_pause_seconds": _finite(thresholds.max_inner_pause_seconds),
            "min_runner_up_margin": thresholds.min_runner_up_margin,
            "min_speech_margin": _finite(thresholds.min_speech_margin),
            "min_object_margin": _finite(thresholds.min_object_margin),
            "confirm_confidence": thresholds.confirm_confidence}


def hold_out(outcomes: list[Outcome], family: str, parser: Parser,
             margins: tuple[float, ...] = RUNNER_UP_MARGINS, speech_margins: tuple[float, ...] = (-math.inf,),
             object_margins: tuple[float, ...] = (-math.inf,),
             confidences: tuple[float, ...] = CONFIDENCES) -> dict[str, object]:
    """Calibrate on every family but `family` (and but negatives-only ones); score `family` (held out)
    and, marked as in-family, the families calibrated on."""
    held = [o for o in outcomes if o.recording.family == family]
    rest = [o for o in outcomes if o.recording.family != family
            and o.recording.family in calibration_families(outcomes)]
    thresholds = calibrate(rest, parser, margins, speech_margins, object_margins, confidences)
    thresholds = replace(thresholds, confirm_confidence=calibrate_confirm(rest, thresholds, parser, confidences))
    return {
        "held_out": family,
        "calibrated_on": sorted({o.recording.family or "?" for o in rest}),
        "thresholds": _described(thresholds),
        "held_out_figures": {"files": len(held), "full_accuracy_decoded": decoded_accuracy(held),
                             **figures(held, thresholds, parser), **false_accepts(held, thresholds, parser),
                             **timing(held)},
        "in_family_figures": {"files": len(rest), **figures(rest, thresholds, parser)},
    }

