"""When a decode is acted on, asked back or refused: the thresholds every engine's checks are held to, and the one
function that applies them, at run time and in the held-out calibration (`holdout.py`), which re-decides recorded
decodes under other thresholds. Each engine ships its own values (`pocketsphinx_engine.PocketSphinxConfig`,
`whisper_engine.WHISPER_THRESHOLDS`); a check an engine does not measure is off in its thresholds."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from assistant.speech.recognizer import Ambiguity, WordCheck


@dataclass(frozen=True)
class Thresholds:
    """When a decode is refused; one function (`rejection_reason`) applies them at run time and in
    the held-out calibration, which re-decides recorded decodes under other thresholds. The defaults are
    PocketSphinx's shipped values (its confidence and phone-loop margins mean nothing to another engine)."""

    min_confidence: float = 0.92
    max_inner_pause_seconds: float = 0.5
    min_runner_up_margin: float = 0.0  # 0 turns the runner-up check off
    min_speech_margin: float = -1.4
    """Utterance verification against the flat phone loop, per frame (-inf: off). A decode that fails it is asked
    back (the confirm band), not acted on. Calibrated with the confidence on all three families; held out it
    accepts more instructions rightly and no more wrongly (docs/speech.md, "Verification")."""
    min_object_margin: float = -math.inf  # -inf: no object-word verification against the flat phone loop
    confirm_confidence: float = 0.83
    """The confirm band [confirm_confidence, min_confidence): a decode that passes every other check is not
    acted on but asked back ("Did you say ...?"); below it, refused. Chosen on recordings/voices/ in a
    4-object scene, as min_confidence was: the lowest value at which every family still refuses >= 95 %
    of its negatives without asking (`holdout.calibrate_confirm`; docs/speech.md, "The confirm band").
    min_confidence or above: no band."""
    refuse_repeated_phrases: bool = True
    """Refuse a transcript that says a phrase twice in a row ("behind the bowl behind the bowl"): no instruction
    does, and the grammar's locatives allow it, so a decoder that loops (Whisper's known failure on unclear
    audio) would otherwise name a referent nobody described."""

    @property
    def band_open(self) -> bool:
        return self.confirm_confidence < self.min_confidence

    @property
    def lenient(self) -> Thresholds:
        """What the confirm band asks: the confidence down to the band's floor, and no verification against
        the flat phone loop (a decode the verification doubts is asked back, not acted on). No band: the same."""
        if not self.band_open:
            return self
        return replace(self, min_confidence=self.confirm_confidence, min_speech_margin=-math.inf,
                       min_object_margin=-math.inf)

    @property
    def verifies(self) -> bool:
        """Whether the flat phone-loop decode is needed (either verification threshold is set)."""
        return self.min_speech_margin > -math.inf or self.min_object_margin > -math.inf


def repeated_phrase(words: list[str], shortest: int = 2) -> str | None:
    """The longest phrase of at least `shortest` words said twice in a row in `words` (None: none is)."""
    for length in range(len(words) // 2, shortest - 1, -1):
        for start in range(len(words) - 2 * length + 1):
            if words[start:start + length] == words[start + length:start + 2 * length]:
                return " ".join(words[start:start + length])
    return None


def rejection_reason(confidence: float, inner_pause: float | None, runner_up: Ambiguity | None,
                     transcript: str, thresholds: Thresholds, speech_margin: float | None = None,
                     object_checks: tuple[WordCheck, ...] = ()) -> str | None:
    """Why a grammar decode must not be acted on (None: accept). The verification margins are only
    looked at when their thresholds are set; unmeasured (None, empty) then refuses."""
    if confidence < thresholds.min_confidence:
        return f"low confidence {confidence:.2f} < {thresholds.min_confidence:.2f} (heard {transcript!r})"
    if inner_pause is not None and inner_pause > thresholds.max_inner_pause_seconds:
        return (f"{inner_pause:.1f} s of the speech fit no instruction word (heard {transcript!r}): "
                "not an instruction, or not for me")
    if thresholds.refuse_repeated_phrases and (repeated := repeated_phrase(transcript.split())) is not None:
        return f"{repeated!r} twice in a row is no instruction (heard {transcript!r})"
    if runner_up is not None and thresholds.min_runner_up_margin > 0 and runner_up.margin < thresholds.min_runner_up_margin:
        return runner_up.describe() + f" (heard {transcript!r})"
    if thresholds.min_speech_margin > -math.inf and (speech_margin is None or speech_margin < thresholds.min_speech_margin):
        shown = "not measured" if speech_margin is None else f"{speech_margin:.2f}"
        return (f"the words fit the audio worse than free phones do ({shown} < {thresholds.min_speech_margin:.2f} "
                f"per frame; heard {transcript!r})")
    if thresholds.min_object_margin > -math.inf:
        weakest = min(object_checks, key=lambda c: c.margin, default=None)
        if weakest is None or weakest.margin < thresholds.min_object_margin:
            shown = "no object word verified" if weakest is None else (
                f"{weakest.words!r} fits its audio worse than free phones do ({weakest.margin:.2f} < "
                f"{thresholds.min_object_margin:.2f} per frame)")
            return f"{shown} (heard {transcript!r})"
    return None


def in_confirm_band(confidence: float, inner_pause: float | None, runner_up: Ambiguity | None, transcript: str,
                    thresholds: Thresholds, speech_margin: float | None = None,
                    object_checks: tuple[WordCheck, ...] = ()) -> bool:
    """Whether a decode is not to be acted on but asked back: refused under `thresholds`, accepted under
    their confirm band (`Thresholds.lenient`: a confidence in the band, or a failed verification)."""
    return (thresholds.band_open
            and rejection_reason(confidence, inner_pause, runner_up, transcript, thresholds,
                                 speech_margin, object_checks) is not None
            and rejection_reason(confidence, inner_pause, runner_up, transcript, thresholds.lenient,
                                 speech_margin, object_checks) is None)
