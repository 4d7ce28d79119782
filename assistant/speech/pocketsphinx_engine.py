"""PocketSphinx, grammar-restricted: the embedded default engine (its US-English model ships in the wheel).

Rejection. A grammar-restricted decoder always finds *some* grammar path, so its best
hypothesis alone cannot say "this was not an instruction". Each utterance is therefore decoded
twice: once with the JSGF grammar, once with an unrestricted phone loop (the `allphone` search
over the same acoustic model). For in-grammar speech the grammar path scores almost as well as
(or better than) the free phone sequence; for silence, noise and off-topic speech it scores
clearly worse. The per-frame score margin is mapped to `confidence = 1 / (1 + exp(-margin))`
and utterances below `min_confidence` are rejected. The default is calibrated on the three
synthesizer families of recordings/voices/ (`assistant bench asr --hold-out`).

Three more checks stand between a decode and an action, each measured on synthesizer families
it was not tuned on (`assistant bench asr --hold-out FAMILY`, docs/speech.md):
- *inner pause*: an instruction is said in one breath; when the grammar decode has to place a long
  stretch of silence or filler between its first and last word, the speech was something else
  (a reading, a conversation) that only a few grammar words were fitted into;
- *runner-up reading*: the utterance is decoded again with the heard subject (then the heard
  reference) left out; when that best other reading scores almost as well, the two readings differ
  in an object word and the recognizer reports the ambiguity instead of acting on either;
- an optional *wake phrase* ("robot"): the grammar's optional first word becomes obligatory;
- *utterance verification* against a flat phone loop (no phone LM: every phone may follow every
  other), decoded only when every other check would act: the grammar path's acoustic score over the
  frames of its words against the phone loop's on the same frames (`speech_margin`); a decode that
  fails it is asked back, not acted on. The same for each object word alone (`object_checks`) is
  measured and optional: held out it did not generalise (docs/speech.md, "Verification against a
  flat phone loop").

Neither N-best rescoring nor lattice word posteriors replace the phone loop: under a JSGF search
`nbest()` offers no alternatives, and word posteriors separate negatives worse (the measurements,
and those of every default below, are in docs/speech.md, "Speech accuracy").
"""

from __future__ import annotations

import hashlib
import math
import time
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from assistant.language.context import SceneContext
from assistant.language.errors import GrammarError, NotUnderstoodError
from assistant.language.grammar import PhraseKind, Vocabulary, compile_jsgf, require_wake
from assistant.language.parser import Parser
from assistant.speech.audio import SAMPLE_RATE, Audio
from assistant.speech.recognizer import Ambiguity, Recognition, WordCheck
from assistant.speech.thresholds import Thresholds, rejection_reason

GRAMMAR_SEARCH = "instruction"
PHONE_SEARCH = "phones"
FLAT_PHONE_SEARCH = "flat_phones"
GRAMMAR_SEGMENT_SCALE = 1024.0
"""The grammar search's word segments report acoustic scores 2**10 times as large as the phone loop's
segments (PocketSphinx's SENSCR_SHIFT: one of the two reports the unshifted score); divided by it,
the two are per-frame comparable (checked on the voice corpus: words heard right score about -2 to +1
per frame against the loop, off-topic speech fitted into the grammar mostly -2 to -6)."""
CONTEXT_SEARCHES_KEPT = 64
"""Scene grammars kept compiled (a repeated instruction is heard in the same scene again; the
runner-up decodes add one grammar per object left out)."""
FILLER_PREFIXES = ("<", "[", "+")
"""PocketSphinx's silence and noise words (<sil>, [NOISE], ++...++): no grammar word starts so."""


REFERRING_THRESHOLDS = Thresholds(min_confidence=0.87, max_inner_pause_seconds=0.5, min_runner_up_margin=0.0,
                                  min_speech_margin=-1.9, confirm_confidence=0.79)
"""The thresholds in a grammar with the words that tell look-alikes apart ("the red mug", `SceneContext.referring`).
Those optional words lower every path's score against the phone loop, so the same utterance scores lower there
(clear espeak-ng speech by about 0.8 in log-odds). Calibrated as `Thresholds` are, on the three synthesizer families
heard in 4-object scenes with that grammar (`bench asr --hold-out each --scene-objects 4 --verify speech
--referring`, docs/speech.md)."""


@dataclass(frozen=True)
class PocketSphinxConfig:
    """Decoder settings: language weight and warp chosen on the even-indexed recordings/, the refusal
    thresholds on the three synthesizer families of recordings/voices/ (docs/speech.md)."""

    language_weight: float = 8.0  # grammar decode -lw (8 instead of PocketSphinx's 15: better on the tuning half)
    phone_language_weight: float = 15.0  # phone-loop decode -lw (kept: lower is slower, no gain)
    phone_beam: float = 1e-48
    """The phone loop's beams (-beam, -pbeam; 1e-48 is PocketSphinx's default)."""
    # Frequency warping (VTLN, inverse_linear) of the front end. 0.92 was chosen on the even-indexed
    # recordings and holds on the odd ones; 1.0 turns it off. It is a mild global
    # warp (human VTLN factors span about 0.88-1.12); re-check it on real speakers.
    warp: float = 0.92
    # The three refusal thresholds (one definition: `Thresholds`), calibrated on all three synthesizer
    # families of recordings/voices/ in a 4-object scene, each family also held out in turn
    # (docs/speech.md, "Voices nothing was tuned on").
    min_confidence: float = Thresholds.min_confidence
    max_inner_pause_seconds: float = Thresholds.max_inner_pause_seconds
    min_speech_margin: float = Thresholds.min_speech_margin
    min_object_margin: float = Thresholds.min_object_margin
    """Verification against the flat phone loop (-inf: off; the speech margin ships on, the object words' off;
    held-out figures in docs/speech.md)."""
    confirm_confidence: float = Thresholds.confirm_confidence
    """The floor of the confirm band (`Thresholds.confirm_confidence`): asked back, not acted on."""
    min_runner_up_margin: float = Thresholds.min_runner_up_margin
    """0: no runner-up decodes. Held out, the check never helped: on each split, thresholds calibrated
    with it accepted as many or fewer of the held-out family's instructions rightly (festival-slt:
    6 of 40 instead of 17) and no fewer wrongly, and it costs up to two more grammar decodes. So it
    is measured (`bench asr --hold-out`) and available (`PocketSphinxConfig(min_runner_up_margin=...)`),
    not on by default."""
    wake: str | None = None
    """A wake phrase the instruction must start with (None: optional address, as in the grammar)."""
    dither_seed: int = 0  # +-1 LSB deterministic dither: digital silence otherwise upsets CMN
    acoustic_model: Path | None = None
    """A model directory in place of the wheel's en-us one: one that `assistant train asr` adapted
    (`assistant.speech.adaptation.AdaptedModel.recognizer_config` sets warp and threshold to match)."""
    referring_thresholds: Thresholds | None = REFERRING_THRESHOLDS
    """The thresholds where the grammar holds the referring words (None: the ones above in every grammar, as for
    an adapted model, whose card's threshold was calibrated without them, or when measuring)."""


def model_dir() -> Path:
    import pocketsphinx

    return Path(pocketsphinx.get_model_path())


def dictionary_words(path: Path) -> set[str]:
    """Words of a CMU-style dictionary ("word(2)" alternates folded into "word")."""
    words = set()
    with open(path, encoding="utf-8", errors="replace") as lines:
        for line in lines:
            if line.strip():
                words.add(line.split(maxsplit=1)[0].split("(")[0].lower())
    return words


def missing_pronunciations(vocabulary: Vocabulary, dictionary: Path | None = None) -> list[str]:
    """Grammar words the PocketSphinx dictionary cannot pronounce (empty when all are there)."""
    dictionary = dictionary or model_dir() / "en-us" / "cmudict-en-us.dict"
    known = dictionary_words(dictionary)
    return [w for w in vocabulary.words() if w not in known]


def dithered_pcm(audio: Audio, seed: int) -> bytes:
    """16-bit PCM with +-1 LSB of repeatable dither (digital silence otherwise upsets CMN).

    Acoustic-model adaptation computes its features from exactly these bytes, as decoding does.
    """
    rng = np.random.default_rng(seed)
    dithered = np.clip(
        audio.samples.astype(np.int32) + rng.integers(-1, 2, len(audio.samples)), -32768, 32767
    )
    return dithered.astype("<i2").tobytes()


class PocketSphinxRecognizer:
    """Decodes 16 kHz audio against the JSGF compiled from grammar/, with a phone-loop check."""

    name = "pocketsphinx"

    def __init__(self, vocabulary: Vocabulary, config: PocketSphinxConfig = PocketSphinxConfig()):
        from pocketsphinx import Decoder

        missing = missing_pronunciations(vocabulary)
        if missing:
            raise GrammarError(
                "grammar words missing from PocketSphinx's dictionary: " + ", ".join(missing)
            )
        self.config = config
        common = dict(samprate=SAMPLE_RATE, loglevel="FATAL", dither=False)
        if config.warp != 1.0:
            common.update(warp_type="inverse_linear", warp_params=f"{config.warp:g}")
        if config.acoustic_model is not None:
            common.update(hmm=str(config.acoustic_model))
        # Two decoders, because -lw is per decoder: the grammar decode and the phone loop.
        self._vocabulary = vocabulary
        self._parser = Parser(vocabulary)
        self._grammar = Decoder(lw=config.language_weight, **common)
        self._grammar.add_jsgf_string(GRAMMAR_SEARCH, self._jsgf(None))
        self._grammar.activate_search(GRAMMAR_SEARCH)
        self._phones = Decoder(lw=config.phone_language_weight, beam=config.phone_beam, pbeam=config.phone_beam,
                               **common)
        self._phones.add_allphone_file(
            PHONE_SEARCH, str(model_dir() / "en-us" / "en-us-phone.lm.bin")
        )
        self._phones.activate_search(PHONE_SEARCH)
        self._common = common
        self._flat: object | None = None  # the flat phone loop, built when a verification first needs it
        self._context_searches: OrderedDict[str, None] = OrderedDict()

    @property
    def thresholds(self) -> Thresholds:
        c = self.config
        return Thresholds(min_confidence=c.min_confidence, max_inner_pause_seconds=c.max_inner_pause_seconds,
                          min_runner_up_margin=c.min_runner_up_margin, min_speech_margin=c.min_speech_margin,
                          min_object_margin=c.min_object_margin, confirm_confidence=c.confirm_confidence)

    def thresholds_for(self, context: SceneContext | None) -> Thresholds:
        """The thresholds that decide a decode heard with `context`'s grammar."""
        if context is not None and context.referring and self.config.referring_thresholds is not None:
            return replace(self.config.referring_thresholds, min_runner_up_margin=self.config.min_runner_up_margin)
        return self.thresholds

    def _flat_loop(self):
        """A phone loop without a phone LM (uniform transitions): its segments' acoustic scores add up to
        its path score, so any stretch of frames can be compared with the grammar path's words."""
        if self._flat is None:
            from pocketsphinx import Decoder

            self._flat = Decoder(lw=self.config.phone_language_weight, **self._common)
            self._flat.add_allphone_file(FLAT_PHONE_SEARCH, None)
            self._flat.activate_search(FLAT_PHONE_SEARCH)
        return self._flat

    def _verify(self, pcm: bytes, transcript: str) -> tuple[float | None, tuple[WordCheck, ...]]:
        """(speech margin, object-word checks) of the last grammar decode against the flat phone loop."""
        words = [(s.word, s.start_frame, s.end_frame, s.ascore) for s in self._grammar.seg() or ()
                 if not s.word.startswith(FILLER_PREFIXES)]
        flat = self._flat_loop()
        self._decode(flat, pcm)
        phones = [(s.start_frame, s.end_frame, _log(s.ascore)) for s in flat.seg() or ()]

        def margin(segments) -> tuple[float, int]:
            grammar = sum(_log(a) for _, _, _, a in segments) / GRAMMAR_SEGMENT_SCALE
            loop = sum(score * shared / (e - b + 1) for b, e, score in phones for _, sf, ef, _ in segments
                       if (shared := _overlap(b, e, sf, ef)) > 0)
            return grammar - loop, sum(ef - sf + 1 for _, sf, ef, _ in segments)

        if not words or not phones:
            return None, ()
        total, frames = margin(words)
        speech = round(total * 1000.0 / frames, 4) if math.isfinite(total) else -math.inf
        tokens = self._parser.spot(transcript)
        if sum(len(t.words.split()) for t in tokens) != len(words):
            return speech, ()  # the transcript's words and the segments do not line up: no word checks
        checks = []
        for token in tokens:
            if token.phrase is not None and token.phrase.kind is PhraseKind.OBJECT:
                value, n = margin(words[token.start:token.start + len(token.words.split())])
                checks.append(WordCheck(token.words, round(value * 1000.0 / n, 4) if math.isfinite(value) else -math.inf))
        return speech, tuple(checks)

    def _jsgf(self, context: SceneContext | None) -> str:
        """The grammar for `context`; with a wake phrase, its optional first address slot made obligatory."""
        return require_wake(compile_jsgf(self._vocabulary, context), self.config.wake)

    def _activate(self, context: SceneContext | None) -> None:
        """Switch the grammar decoder to the search for `context` (compiled once, the last few kept)."""
        if context is None or context.is_open:
            self._grammar.activate_search(GRAMMAR_SEARCH)
            return
        jsgf = self._jsgf(context)
        name = "scene_" + hashlib.sha1(jsgf.encode()).hexdigest()[:12]
        if name not in self._context_searches:
            self._grammar.add_jsgf_string(name, jsgf)
            self._context_searches[name] = None
        self._context_searches.move_to_end(name)
        self._grammar.activate_search(name)
        while len(self._context_searches) > CONTEXT_SEARCHES_KEPT:
            self._grammar.remove_search(self._context_searches.popitem(last=False)[0])

    def _decode(self, decoder, pcm: bytes) -> tuple[str, float]:
        """(hypothesis, natural-log path score) of one full-utterance decode."""
        # The front end carries state across utterances (the noise estimate of `remove_noise`):
        # re-initialised before each decode, a file's result does not depend on what was decoded
        # before it (without: the same file twice gave "... of a bowl", then "... of an bowl").
        decoder.reinit_feat()
        decoder.start_utt()
        decoder.process_raw(pcm, full_utt=True)
        decoder.end_utt()
        hyp = decoder.hyp()
        if hyp is None or hyp.score <= 0.0:
            return "", -math.inf
        return hyp.hypstr, math.log(hyp.score)

    def _inner_pause(self) -> float:
        """Seconds of silence/filler the last grammar decode placed between its first and last word."""
        segments = [(s.word, s.start_frame, s.end_frame) for s in self._grammar.seg()]
        words = [i for i, (w, _, _) in enumerate(segments) if not w.startswith(FILLER_PREFIXES)]
        if not words:
            return 0.0
        inner = segments[words[0]:words[-1] + 1]
        return sum(e - b + 1 for w, b, e in inner if w.startswith(FILLER_PREFIXES)) / 100.0

    def _runner_up(self, pcm: bytes, transcript: str, score: float, frames: int,
                   context: SceneContext | None) -> Ambiguity | None:
        """The closest reading that names another subject or reference, decoded with the heard one left out."""
        try:
            heard = self._parser.parse(transcript)
        except NotUnderstoodError:
            return None
        every = frozenset(self._vocabulary.objects)
        base = context or SceneContext()
        best: Ambiguity | None = None
        for slot, name in (("subject", heard.subject), ("reference", heard.reference)):
            allowed = (base.subjects if slot == "subject" else base.references) or every
            others = frozenset(allowed) - {name}
            if not others & every:
                continue
            narrowed = (SceneContext(others, base.references) if slot == "subject"
                        else SceneContext(base.subjects, others))
            self._activate(narrowed)
            other_text, other_score = self._decode(self._grammar, pcm)
            if not other_text:
                continue
            try:
                other = self._parser.parse(other_text)
            except NotUnderstoodError:
                continue
            alternative = other.subject if slot == "subject" else other.reference
            margin = (score - other_score) * 1000.0 / frames
            if alternative != name and (best is None or margin < best.margin):
                best = Ambiguity(slot, name, alternative, round(margin, 4))
        return best

    def recognize(self, audio: Audio, context: SceneContext | None = None) -> Recognition:
        start = time.perf_counter()
        self._activate(context)
        pcm = dithered_pcm(audio, self.config.dither_seed)
        transcript, grammar_score = self._decode(self._grammar, pcm)
        frames = max(self._grammar.n_frames(), 1)
        rejection = None
        confidence = 0.0
        inner_pause = runner_up = speech_margin = None
        object_checks: tuple[WordCheck, ...] = ()
        unsure = False
        if not transcript:
            rejection = "no instruction recognised (silence or noise?)"
        else:
            inner_pause = self._inner_pause()
            _, phone_score = self._decode(self._phones, pcm)
            margin = (grammar_score - phone_score) * 1000.0 / frames
            confidence = 1.0 / (1.0 + math.exp(-max(min(margin, 50.0), -50.0)))
            strict = self.thresholds_for(context)
            band = replace(strict.lenient, min_speech_margin=-math.inf, min_object_margin=-math.inf)
            rejection = rejection_reason(confidence, inner_pause, None, transcript, band)
            # The flat loop only for what the other checks would act on; the band asks without it.
            if rejection is None and strict.verifies and confidence >= strict.min_confidence:
                speech_margin, object_checks = self._verify(pcm, transcript)
            if rejection is None and strict.min_runner_up_margin > 0:
                runner_up = self._runner_up(pcm, transcript, grammar_score, frames, context)
                rejection = rejection_reason(confidence, inner_pause, runner_up, transcript, band)
            if rejection is None:  # passed the band's checks: refused by the strict ones, it is only unsure
                rejection = rejection_reason(confidence, inner_pause, runner_up, transcript, strict,
                                             speech_margin, object_checks)
                unsure = rejection is not None and strict.band_open
        return Recognition(
            transcript=transcript,
            confidence=round(confidence, 4),
            engine=self.name,
            seconds=time.perf_counter() - start,
            audio_seconds=audio.seconds,
            rejection=rejection,
            ambiguity=runner_up if rejection is not None and runner_up is not None
            and runner_up.margin < self.config.min_runner_up_margin else None,
            inner_pause_seconds=inner_pause,
            runner_up=runner_up,
            speech_margin=speech_margin,
            object_checks=object_checks,
            unsure=unsure,
        )


def _log(value: float) -> float:
    """Natural log of a segment score (a score that underflowed to 0 is -inf)."""
    return math.log(value) if value > 0.0 else -math.inf


def _overlap(begin: int, end: int, other_begin: int, other_end: int) -> int:
    """Frames two inclusive frame ranges share."""
    return max(0, min(end, other_end) - max(begin, other_begin) + 1)
