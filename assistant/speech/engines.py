"""Choosing a recognizer engine by name: pocketsphinx, vosk, or auto (Vosk when a model is found)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from assistant.language.grammar import Vocabulary
from assistant.speech.errors import EngineUnavailableError
from assistant.speech.pocketsphinx_engine import PocketSphinxRecognizer
from assistant.speech.recognizer import Recognizer
from assistant.speech.vosk_engine import MODEL_HINT, VoskRecognizer

ENGINES = ("auto", "pocketsphinx", "vosk")
VOSK_MODEL_ENV = "VOSK_MODEL_PATH"


def find_vosk_model(explicit: Path | str | None, environ: Mapping[str, str] = os.environ) -> Path | None:
    """The model directory from --vosk-model, else $VOSK_MODEL_PATH, else None."""
    value = explicit if explicit is not None else environ.get(VOSK_MODEL_ENV)
    return Path(value) if value else None


def make_recognizer(
    engine: str,
    vocabulary: Vocabulary,
    vosk_model: Path | str | None = None,
    environ: Mapping[str, str] = os.environ,
) -> Recognizer:
    """Build the named engine; "auto" takes Vosk if a model directory exists, else PocketSphinx."""
    model = find_vosk_model(vosk_model, environ)
    if engine == "auto":
        engine = "vosk" if model is not None and model.is_dir() else "pocketsphinx"
    if engine == "pocketsphinx":
        return PocketSphinxRecognizer(vocabulary)
    if engine == "vosk":
        if model is None:
            raise EngineUnavailableError(f"the vosk engine needs a model: {MODEL_HINT}")
        if not model.is_dir():
            raise EngineUnavailableError(f"Vosk model directory not found: {model}; {MODEL_HINT}")
        return VoskRecognizer(model, vocabulary)
    raise EngineUnavailableError(f"unknown engine {engine!r}; choose one of {', '.join(ENGINES)}")
