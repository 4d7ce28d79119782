"""Vosk (Kaldi), grammar-restricted with the phrase list compiled from grammar/.

Needs a model directory (none can be downloaded on the build machines; see docs/speech.md, "Using Vosk"). Rejection:
the phrase list ends in "[unk]", so out-of-vocabulary speech decodes to "[unk]" and is rejected;
otherwise the lowest per-word confidence must reach `min_confidence`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from assistant.language.context import SceneContext
from assistant.language.grammar import UNKNOWN_WORD, Vocabulary, compile_vosk_phrases
from assistant.speech.audio import SAMPLE_RATE, Audio
from assistant.speech.errors import EngineUnavailableError
from assistant.speech.recognizer import Recognition

MODEL_HINT = (
    "download an English model (e.g. vosk-model-small-en-us-0.15 from "
    "https://alphacephei.com/vosk/models), unpack it, and pass --vosk-model DIR or set VOSK_MODEL_PATH"
)


class VoskRecognizer:
    """Decodes with a Vosk model directory, restricted to the grammar's phrases."""

    name = "vosk"

    def __init__(self, model_path: Path | str, vocabulary: Vocabulary, min_confidence: float = 0.6):
        model_path = Path(model_path)
        if not (model_path / "am").is_dir() and not (model_path / "final.mdl").exists():
            raise EngineUnavailableError(
                f"{model_path} is not a Vosk model directory (no am/ inside); {MODEL_HINT}"
            )
        try:
            import vosk
        except ImportError as error:
            raise EngineUnavailableError(f"cannot import vosk ({error}); pip install vosk") from None
        vosk.SetLogLevel(-1)
        self._vosk = vosk
        try:
            self._model = vosk.Model(str(model_path))
        except Exception as error:  # vosk raises a bare Exception for a bad model
            raise EngineUnavailableError(f"cannot load Vosk model {model_path}: {error}") from None
        self._vocabulary = vocabulary
        self.min_confidence = min_confidence

    def recognize(self, audio: Audio, context: SceneContext | None = None) -> Recognition:
        start = time.perf_counter()
        grammar = json.dumps(compile_vosk_phrases(self._vocabulary, context))
        recognizer = self._vosk.KaldiRecognizer(self._model, SAMPLE_RATE, grammar)
        recognizer.SetWords(True)
        recognizer.AcceptWaveform(audio.pcm16())
        result = json.loads(recognizer.FinalResult())
        words = result.get("result", [])
        transcript = " ".join(w["word"] for w in words if w["word"] != UNKNOWN_WORD)
        confidence = min((w.get("conf", 0.0) for w in words), default=0.0)
        rejection = None
        if not words:
            rejection = "no instruction recognised (silence or noise?)"
        elif any(w["word"] == UNKNOWN_WORD for w in words):
            rejection = f"words outside the grammar (heard {result.get('text', '')!r})"
        elif confidence < self.min_confidence:
            rejection = f"low confidence {confidence:.2f} < {self.min_confidence:.2f} (heard {transcript!r})"
        return Recognition(
            transcript=transcript,
            confidence=round(float(confidence), 4),
            engine=self.name,
            seconds=time.perf_counter() - start,
            audio_seconds=audio.seconds,
            rejection=rejection,
        )
