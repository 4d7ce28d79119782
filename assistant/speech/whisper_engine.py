"""Whisper tiny.en decoding constrained to the grammar, with a confidence from what it would have written freely.

The same JSGF grammar PocketSphinx listens for (scene objects, referring words) becomes a word graph
(`word_graph`); a beam search over Whisper's tokens only extends a hypothesis by tokens that spell a word the
graph allows next (any capitalisation, with punctuation between words). Whisper was trained on
680 000 hours of real speech, none of it the synthesizers or voices this project tests with.

Confidence: at every step the constrained token's log-probability is compared with the best token Whisper
would have chosen without the grammar; a word's deviation is the sum over its tokens (the end of the
utterance counts as a word), and the confidence is exp of the mean deviation per word: a per-word
likelihood ratio of the grammar against Whisper's own free choice, the classic filler-model confidence.
Speech the grammar explains scores near 1; a misheard object ("the mud" forced to "the mug") or speech that
is no instruction ("what time is it" forced into one) scores low.
The garbage model is Whisper itself: there is no separate out-of-grammar path to tune.

Runner-up: a confident decode may still have heard one scene object for another (Whisper's own free choice
was "brick" where a diphone voice said "book"). Where the decode names the subject or the reference, every
other object the grammar allowed there is compared with it in the same decoder row, from the first token where
their spellings part; when one comes within `Thresholds.min_runner_up_margin`, the recognizer asks which of
the two was meant instead of acting (`Recognition.ambiguity`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from assistant.language.context import SceneContext
from assistant.language.grammar import PhraseKind, Vocabulary, compile_jsgf, compile_phrase_table, require_wake
from assistant.speech.audio import Audio
from assistant.speech.thresholds import Thresholds, in_confirm_band, rejection_reason
from assistant.speech.recognizer import Ambiguity, Recognition, WordCheck
from assistant.speech.whisper_model import HOP, WINDOW_FRAMES, Whisper, find_model_dir, log_mel, read_ctranslate2
from assistant.speech.whisper_model import Vocabulary as TokenVocabulary
from assistant.speech.word_graph import WordGraph, compile_word_graph

PUNCTUATION = (",", ".", "?", "!")
OBJECT_RULES = frozenset({"subject", "reference", "landmark"})
"""The grammar's rules whose words (articles aside) name the objects: checked word by word."""
SLOTS = ("subject", "reference")
"""The rules whose object may be misheard as another object of the scene (the runner-up)."""

WHISPER_THRESHOLDS = Thresholds(min_confidence=0.32, max_inner_pause_seconds=math.inf, min_runner_up_margin=3.0,
                                min_speech_margin=-math.inf, min_object_margin=-math.inf, confirm_confidence=0.04)
"""When a Whisper decode is acted on (confidence >= 0.32 and no other scene object within 3 nats of the heard
one), asked which object (the runner-up within 3 nats), asked back (0.04 <= confidence < 0.32) or
refused. Chosen as the PocketSphinx thresholds are, on all three families of recordings/voices/ in a 4-object scene
(`bench asr --engine whisper --hold-out each --scene-objects 4`, "calibrated_on_all"); the object-word check was
in the calibration grid and is off because it helped no family. The phone-loop checks are PocketSphinx's."""


@dataclass(frozen=True)
class WhisperConfig:
    """model_dir: None takes the installed weights package; beam: hypotheses kept per step;
    trim_window: encode only the audio (plus `trim_padding_seconds`) instead of the full 30-s window
    (faster; Whisper was trained on full windows); thresholds: when a decode is refused or asked back."""

    model_dir: Path | None = None
    beam: int = 4
    trim_window: bool = True
    trim_padding_seconds: float = 1.0
    max_tokens: int = 48
    shortlist: int = 8192
    """Score Whisper's `shortlist` most frequent tokens (BPE ids are in merge order) and every token that
    spells part of a grammar word; the free choice and the normalisation are over these."""
    half_precision_decoder: bool = True
    """Keep the decoder's weights and the output projection in float16 (`whisper_model.HalfLinear`): the
    precision the weights ship in, and a faster decoder step on a CPU, which the beam's steps are bound by."""
    thresholds: Thresholds = WHISPER_THRESHOLDS
    wake: str | None = None
    """A wake phrase the instruction must start with (None: optional address, as in the grammar)."""


def _object_phrases(words: tuple[tuple[str, str], ...], rules: frozenset[str] | tuple[str, ...],
                   articles: frozenset[str]) -> list[tuple[int, int]]:
    """The [start, end) word spans of each object phrase ("rubber duck" as one) heard in one of `rules`:
    consecutive words of one rule, articles aside."""
    spans: list[tuple[int, int]] = []
    for i, (word, rule) in enumerate(words):
        if rule not in rules or word in articles:
            continue
        if spans and spans[-1][1] == i and words[spans[-1][0]][1] == rule:
            spans[-1] = (spans[-1][0], i + 1)
        else:
            spans.append((i, i + 1))
    return spans


@dataclass(frozen=True)
class _Reading:
    """One way the grammar explains a token sequence: where in the word graph it is, the word being spelled,
    the words completed (with the rule each was heard in), each word's deviation from the free choice and the
    tokens it spans ([start, end) into the sequence)."""

    walk: frozenset[int]
    partial: str = ""
    words: tuple[tuple[str, str], ...] = ()
    deviations: tuple[float, ...] = ()
    current: float = 0.0  # the deviation of the word being spelled so far
    after_punctuation: bool = False
    spans: tuple[tuple[int, int], ...] = ()
    word_start: int = 0  # the first token of the word being spelled


@dataclass(frozen=True)
class _Hypothesis:
    """A token sequence and every reading of it the grammar allows (" in" may end "in" or begin "inside"): a
    beam of token sequences, not of readings, so that ties between readings of one sequence cannot crowd out
    other sequences, and nothing depends on the order in which a set is walked."""

    tokens: tuple[int, ...]
    score: float
    readings: tuple[_Reading, ...]
    rows: tuple[np.ndarray, ...] = ()
    """The log-probabilities (over the shortlist) each token was chosen from: what else could have been said."""


@dataclass(frozen=True)
class _Step:
    """One way a token extends a reading: the new partial word, and the word it completes with the rule it
    completes in (None: not yet); punctuation between words leaves both empty."""

    token: int
    partial: str
    completes: tuple[str, str] | None


@dataclass(frozen=True)
class Decode:
    """The grammar's best reading: words with the rule each was heard in, each word's deviation from the free
    choice (natural log; the last entry is the end of the utterance), and the mean token log-probability."""

    words: tuple[tuple[str, str], ...]
    deviations: tuple[float, ...]
    mean_log_prob: float
    runner_up: Ambiguity | None = None
    """The other scene object that comes closest to one the decode names (the module's "Runner-up")."""

    @property
    def transcript(self) -> str:
        return " ".join(word for word, _ in self.words)

    @property
    def confidence(self) -> float:
        """exp of the mean deviation per word (the end included): 1 when every word is the free choice."""
        return math.exp(sum(self.deviations) / len(self.deviations)) if self.words else 0.0

    def object_checks(self, articles: frozenset[str]) -> tuple[WordCheck, ...]:
        """Each object phrase of the subject and the reference ("rubber duck" as one), with its deviation."""
        return tuple(WordCheck(" ".join(word for word, _ in self.words[i:j]), round(sum(self.deviations[i:j]), 4))
                     for i, j in _object_phrases(self.words, OBJECT_RULES, articles))


@lru_cache(maxsize=2)
def _load(model_dir: Path, half_precision_decoder: bool) -> tuple[Whisper, TokenVocabulary, dict[str, int]]:
    """The network, its tokens, and the text tokens by what they spell (loaded once per process)."""
    model = Whisper.from_ctranslate2(read_ctranslate2(model_dir / "model.bin"))
    if half_precision_decoder:
        model.halve_decoder()
    tokens = TokenVocabulary.load(model_dir / "vocabulary.txt")
    return model, tokens, tokens.by_text(tokens.id("<|endoftext|>"))  # ids below the end token spell text


def _spellings(word: str) -> set[str]:
    """How Whisper may write a grammar word inside a sentence: with its leading space, in lower or title case."""
    return {" " + word, " " + word[0].upper() + word[1:]}


class WhisperRecognizer:
    """Grammar-constrained Whisper; the same `recognize(audio, context)` as the PocketSphinx engine."""

    name = "whisper"

    def __init__(self, vocabulary: Vocabulary, config: WhisperConfig = WhisperConfig()):
        self.config = config
        self._vocabulary = vocabulary
        self._articles = frozenset(vocabulary.articles)
        directory = find_model_dir(config.model_dir)
        self._model, self._tokens, by_text = _load(directory, config.half_precision_decoder)
        self._eot = self._tokens.id("<|endoftext|>")
        self._prompt = [self._tokens.id("<|startoftranscript|>"), self._tokens.id("<|notimestamps|>")]
        self._by_text = by_text
        self._punctuation = [by_text[p] for p in PUNCTUATION if p in by_text]
        pieces = {by_text[spelling[i:j]] for word in vocabulary.words() for spelling in _spellings(word)
                  for i in range(len(spelling)) for j in range(i + 1, len(spelling) + 1) if spelling[i:j] in by_text}
        shortlist = sorted(set(range(min(config.shortlist, self._eot))) | pieces | set(self._punctuation) | {self._eot})
        self._column = {token: column for column, token in enumerate(shortlist)}
        self._projection = self._model.embedding.weight.detach()[shortlist].contiguous()
        if config.half_precision_decoder:
            self._projection = self._projection.half()
        self._graphs: dict[str, WordGraph] = {}
        self._step_cache: dict[tuple, list[_Step]] = {}
        self._phrases = compile_phrase_table(vocabulary).entries
        self._objects_of_first_word: dict[str, frozenset[str]] = {}
        for name, phrases in vocabulary.objects.items():
            for first in {phrase.split()[0] for phrase in phrases}:
                self._objects_of_first_word[first] = self._objects_of_first_word.get(first, frozenset()) | {name}
        self._spelled: dict[str, list[tuple[int, ...]]] = {}

    def _graph(self, context: SceneContext | None) -> WordGraph:
        jsgf = require_wake(compile_jsgf(self._vocabulary, context), self.config.wake)
        if jsgf not in self._graphs:
            if len(self._graphs) >= 64:  # a study or a corpus run meets many scenes: keep the memory bounded
                self._graphs.clear()
                self._step_cache.clear()
            self._graphs[jsgf] = compile_word_graph(jsgf)
        return self._graphs[jsgf]

    def _steps(self, graph: WordGraph, reading: _Reading) -> list[_Step]:
        """Every token that keeps `reading` inside the grammar (computed once per graph position)."""
        key = (id(graph), reading.walk, reading.partial, bool(reading.words), reading.after_punctuation)
        if key not in self._step_cache:
            self._step_cache[key] = self._enumerate_steps(graph, reading)
        return self._step_cache[key]

    def _enumerate_steps(self, graph: WordGraph, reading: _Reading) -> list[_Step]:
        steps = []
        partial = reading.partial
        entries = sorted(graph.next_entries(reading.walk))
        for word in sorted({word for word, _ in entries}):
            rules = [rule for w, rule in entries if w == word]
            for spelling in sorted(_spellings(word)):
                if not spelling.startswith(partial) or len(spelling) == len(partial):
                    continue
                for end in range(len(partial) + 1, len(spelling) + 1):
                    token = self._by_text.get(spelling[len(partial):end])
                    if token is None:
                        continue
                    if end < len(spelling):
                        steps.append(_Step(token, spelling[:end], None))
                    else:
                        steps.extend(_Step(token, "", (word, rule)) for rule in rules)
        if not partial and reading.words and not reading.after_punctuation:
            steps.extend(_Step(token, "", None) for token in self._punctuation)
        return steps

    @staticmethod
    def _extend(graph: WordGraph, reading: _Reading, step: _Step, deviation: float, position: int) -> _Reading:
        """`reading` after `step`, the token at `position` of the sequence."""
        start = reading.word_start if reading.partial else position
        if step.completes is not None:
            word, rule = step.completes
            return _Reading(graph.advance(reading.walk, word, rule), "", reading.words + (step.completes,),
                            reading.deviations + (reading.current + deviation,),
                            spans=reading.spans + ((start, position + 1),))
        if step.partial:
            return _Reading(reading.walk, step.partial, reading.words, reading.deviations, reading.current + deviation,
                            spans=reading.spans, word_start=start)
        # punctuation between words: its cost goes to the next word
        return _Reading(reading.walk, "", reading.words, reading.deviations, reading.current + deviation, True,
                        spans=reading.spans)

    @staticmethod
    def _ends(graph: WordGraph, reading: _Reading) -> bool:
        return not reading.partial and bool(reading.words) and graph.accepts(reading.walk)

    def _encode(self, audio: Audio) -> torch.Tensor:
        samples = audio.samples.astype(np.float32) / 32768.0
        frames = WINDOW_FRAMES
        if self.config.trim_window:
            frames = int(math.ceil((audio.seconds + self.config.trim_padding_seconds) * audio.sample_rate / HOP))
            frames = min(WINDOW_FRAMES, frames + frames % 2)  # the encoder's second conv halves the frames
        return self._model.encode(log_mel(samples, frames)[None])

    def decode(self, audio: Audio, context: SceneContext | None = None) -> Decode:
        """The grammar's best reading of `audio` (no words: no sentence of the grammar could be finished)."""
        graph = self._graph(context)
        features = self._encode(audio)
        cross = self._model.cross_keys_values(features)
        cache: list[list[torch.Tensor]] = [[] for _ in self._model.decoder]
        column = self._column
        logits = self._model.decoder_step(torch.tensor([self._prompt]), 0, cache, cross, self._projection)[:, -1]
        position = len(self._prompt)
        live = [_Hypothesis((), 0.0, (_Reading(graph.start),))]
        finished: list[tuple[float, _Reading, _Hypothesis]] = []
        beam = self.config.beam
        end = column[self._eot]
        for _ in range(self.config.max_tokens):
            log_probs = torch.log_softmax(logits, dim=-1)
            free_best = log_probs.max(dim=-1).values.tolist()
            rows_log_probs = log_probs.numpy()
            candidates: list[tuple[float, int, int]] = []  # (score, row, token; the end token ends)
            extensions: list[dict[int, list[tuple[_Reading, _Step]]]] = []
            for row, hypothesis in enumerate(live):
                by_token: dict[int, list[tuple[_Reading, _Step]]] = {}
                for reading in hypothesis.readings:
                    for step in self._steps(graph, reading):
                        by_token.setdefault(step.token, []).append((reading, step))
                extensions.append(by_token)
                lp = rows_log_probs[row]
                for token in by_token:
                    candidates.append((hypothesis.score + float(lp[column[token]]), row, token))
                if any(self._ends(graph, r) for r in hypothesis.readings):
                    candidates.append((hypothesis.score + float(lp[end]), row, self._eot))
            candidates.sort(key=lambda c: (-c[0], c[1], c[2]))
            chosen: list[_Hypothesis] = []
            rows: list[int] = []
            for score, row, token in candidates[:beam]:  # an end competes for the beam like any token
                parent = live[row]
                deviation = score - parent.score - free_best[row]
                if token == self._eot:
                    ending = min((r for r in parent.readings if self._ends(graph, r)), key=lambda r: r.words)
                    done = replace(ending, deviations=ending.deviations + (deviation,))
                    finished.append((score / (len(parent.tokens) + 1), done, parent))
                    continue
                readings = {self._extend(graph, reading, step, deviation, len(parent.tokens))
                            for reading, step in extensions[row][token]}
                readings = tuple(sorted(readings, key=lambda r: (r.words, r.partial, sorted(r.walk))))
                chosen.append(_Hypothesis(parent.tokens + (token,), score, readings,
                                          parent.rows + (rows_log_probs[row],)))
                rows.append(row)
            if len(finished) >= beam or not chosen or position + 1 >= self._model.max_tokens:
                break
            index = torch.tensor(rows)
            cache = [[k.index_select(0, index), v.index_select(0, index)] for k, v in cache]
            batch_cross = [(k.expand(len(rows), -1, -1, -1), v.expand(len(rows), -1, -1, -1)) for k, v in cross]
            last = torch.tensor([[h.tokens[-1]] for h in chosen])
            logits = self._model.decoder_step(last, position, cache, batch_cross, self._projection)[:, -1]
            position += 1
            live = chosen
        if not finished:
            return Decode((), (), -math.inf)
        mean, best, hypothesis = max(finished, key=lambda f: f[0])
        return Decode(best.words, best.deviations, mean, self._runner_up(graph, best, hypothesis))

    def _runner_up(self, graph: WordGraph, reading: _Reading, hypothesis: _Hypothesis) -> Ambiguity | None:
        """The other scene object closest to the subject or the reference of `reading`: from the first token where
        a spelling of it parts from the tokens heard, how much less likely Whisper found its token there than the
        rest of the heard word (natural log; every object the graph allows in that place, synonyms of the heard
        one aside).

        The heard side is exact; the other object's is its first differing token, an upper bound on what its
        whole spelling would have scored (that path was not decoded), so the margin errs towards asking."""
        walks = [graph.start]
        for word, rule in reading.words:
            walks.append(graph.advance(walks[-1], word, rule))
        closest: Ambiguity | None = None
        for i, j in _object_phrases(reading.words, SLOTS, self._articles):
            rule = reading.words[i][1]
            phrase = self._phrases.get(tuple(word for word, _ in reading.words[i:j]))
            heard = phrase.value if phrase is not None and phrase.kind is PhraseKind.OBJECT else None
            start, word_end = reading.spans[i]
            taken = hypothesis.tokens[start:]
            for other, other_rule in sorted(graph.next_entries(walks[i])):
                names = self._objects_of_first_word.get(other, frozenset())
                if other_rule != rule or heard is None or heard in names or not names:
                    continue
                for spelled in self._token_spellings(other):
                    parted = next((k for k, token in enumerate(spelled) if k >= len(taken) or taken[k] != token), None)
                    if parted is None or start + parted >= word_end:
                        continue  # the tokens heard spell the other word too: nothing tells them apart
                    heard_log_prob = sum(float(hypothesis.rows[k][self._column[hypothesis.tokens[k]]])
                                         for k in range(start + parted, word_end))
                    row = hypothesis.rows[start + parted]
                    margin = round(heard_log_prob - float(row[self._column[spelled[parted]]]), 4)
                    if closest is None or margin < closest.margin:
                        closest = Ambiguity(rule, heard, min(names), margin)
        return closest

    def _token_spellings(self, word: str) -> list[tuple[int, ...]]:
        """The tokens Whisper writes `word` with inside a sentence, lower and title case: the longest token the
        rest of the spelling begins with, again and again (BPE's own choice for the object words)."""
        if word not in self._spelled:
            spelled = []
            for spelling in sorted(_spellings(word)):
                tokens: list[int] = []
                rest = spelling
                while rest:
                    end = max(end for end in range(1, len(rest) + 1) if rest[:end] in self._by_text)
                    tokens.append(self._by_text[rest[:end]])
                    rest = rest[end:]
                spelled.append(tuple(tokens))
            self._spelled[word] = spelled
        return self._spelled[word]

    def recognize(self, audio: Audio, context: SceneContext | None = None) -> Recognition:
        start = time.perf_counter()
        with torch.inference_mode():
            decoded = self.decode(audio, context)
        transcript = decoded.transcript
        confidence = round(decoded.confidence, 4)
        checks = decoded.object_checks(self._articles)
        thresholds = self.config.thresholds
        runner_up = decoded.runner_up
        ambiguity = None
        if not decoded.words:
            rejection, unsure = "no instruction recognised (silence or noise?)", False
        else:
            rejection = rejection_reason(confidence, None, runner_up, transcript, thresholds, None, checks)
            unsure = in_confirm_band(confidence, None, runner_up, transcript, thresholds, None, checks)
            if (runner_up is not None and runner_up.margin < thresholds.min_runner_up_margin
                    and rejection_reason(confidence, None, None, transcript, thresholds, None, checks) is None):
                ambiguity = runner_up  # acted on but for the other object: ask which one
        return Recognition(transcript=transcript, confidence=confidence, engine=self.name,
                           seconds=time.perf_counter() - start, audio_seconds=audio.seconds, rejection=rejection,
                           ambiguity=ambiguity, runner_up=runner_up, unsure=unsure, object_checks=checks)
