"""Adapting PocketSphinx's acoustic model to the voices that will speak to it (MAP, SphinxTrain).

Why: the wheel's en-us model is speaker-independent, trained on people; most of what it gets
wrong over recordings/ is acoustic (the grammar is small). CMU's remedy is adaptation on a few
hundred transcribed utterances of the target speakers: features with the decoder's own front end
(`sphinx_fe`, same warp and dither), forward-backward counts with the model's own alignment
(`bw`), then a maximum-a-posteriori update of the Gaussians, mixture weights and transitions
(`map_adapt`, tau-free Bayesian means). MLLR (`mllr_solve`, one global transform) was measured
too and moved full-instruction accuracy by only about one point, so only MAP is offered.

The rejection threshold moves with the model (adapted, the grammar path fits speech better, and
so does the phone loop it is compared with), so it is re-calibrated: the smallest threshold at
or above the base default that rejects every negative (no-relation) recording given for
adaptation. It is written, with how the model was made, to the model's card (`adaptation.json`);
`AdaptedModel.recognizer_config` gives the matching decoder settings.

Needs Debian's SphinxTrain tools: `apt-get install -y sphinxtrain sphinxbase-utils pocketsphinx`.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from assistant.errors import UsageError
from assistant.language.grammar import Vocabulary
from assistant.speech.audio import read_wav
from assistant.speech.errors import DeviceError
from assistant.speech.manifest import Recording
from assistant.speech.pocketsphinx_engine import (
    PocketSphinxConfig,
    PocketSphinxRecognizer,
    dictionary_words,
    dithered_pcm,
    model_dir,
)
from assistant.speech.sphinx_files import read_sendump, write_s3_array

CARD = "adaptation.json"
CARD_VERSION = 1
MODEL_FILES = ("mdef", "means", "variances", "mixture_weights", "transition_matrices", "feat.params", "noisedict")
MIN_UTTERANCES = 20
MAX_THRESHOLD = 0.99
MIN_THRESHOLD = 0.80
"""The floor of an adapted model's threshold, its own: the unadapted default is calibrated on other
voices (three synthesizer families) and says nothing about one speaker's model."""
THRESHOLD_MARGIN = 0.005
TOOLS = {
    "sphinx_fe": "sphinxbase-utils",
    "pocketsphinx_mdef_convert": "pocketsphinx",
    "bw": "sphinxtrain",
    "map_adapt": "sphinxtrain",
}
TOOL_DIRS = ("/usr/lib/sphinxtrain", "/usr/local/lib/sphinxtrain", "/usr/libexec/sphinxtrain")
"""Where SphinxTrain keeps its programs when they are not on PATH (Debian: /usr/lib/sphinxtrain)."""
INSTALL_HINT = "apt-get install -y sphinxtrain sphinxbase-utils pocketsphinx"


class AdaptationToolsMissingError(DeviceError):
    """SphinxTrain or sphinxbase programs this machine lacks (exit 6)."""


class AdaptationError(UsageError):
    """Adaptation data that cannot be used, or a SphinxTrain step that failed (exit 2)."""


class AcousticModelError(UsageError):
    """A directory given as an adapted acoustic model that is not one (exit 2)."""


SPEAKER_SPECIFIC = ("speaker-specific: adapted to the voices of its recordings only; for anyone else the "
                    "default model does better (adapted on one synthesizer, it refused or misheard most of "
                    "another's instructions: docs/speech.md)")


@dataclass(frozen=True)
class AdaptedModel:
    """An adapted acoustic model directory and its card: how it was made, how to decode with it."""

    path: Path
    method: str
    utterances: int
    speech_seconds: float
    warp: float
    min_confidence: float
    calibration_negatives: int
    created: str
    source: str
    scope: str = SPEAKER_SPECIFIC
    """Whom the model is for: the voices it was adapted on, no one else (the card says so)."""

    def recognizer_config(self, base: PocketSphinxConfig = PocketSphinxConfig()) -> PocketSphinxConfig:
        """Decoder settings for this model: its features' warp and its calibrated threshold, in every grammar. It was
        calibrated without the runner-up check and without verification against the flat phone loop, so both stay
        off, as they were when the card was written (the speech margin and the referring thresholds are the default
        model's)."""
        return replace(base, acoustic_model=self.path, warp=self.warp, min_confidence=self.min_confidence,
                       min_runner_up_margin=0.0, min_speech_margin=-math.inf, referring_thresholds=None)

    def describe(self) -> str:
        return (f"acoustic model {self.path} ({self.method}-adapted on {self.utterances} utterances, "
                f"threshold {self.min_confidence:.3f})")

    @classmethod
    def load(cls, path: Path | str) -> "AdaptedModel":
        path = Path(path)
        hint = "build one with: assistant train asr --recordings DIR --out " + str(path)
        if not path.is_dir():
            raise AcousticModelError(f"acoustic model directory not found: {path}; {hint}")
        missing = [name for name in (*MODEL_FILES, CARD) if not (path / name).is_file()]
        if missing:
            raise AcousticModelError(f"{path} is not an adapted acoustic model (missing {', '.join(missing)}); {hint}")
        try:
            card = json.loads((path / CARD).read_text(encoding="utf-8"))
            if card.get("version") != CARD_VERSION:
                raise AcousticModelError(
                    f"{path / CARD} is version {card.get('version')!r}, this assistant reads {CARD_VERSION}; {hint}")
            fields = {k: card[k] for k in cls.__dataclass_fields__ if k not in ("path", "scope")}
            fields["scope"] = card.get("scope", SPEAKER_SPECIFIC)
        except (json.JSONDecodeError, KeyError, AttributeError) as error:
            raise AcousticModelError(f"{path / CARD} is malformed ({error}); {hint}") from None
        return cls(path=path, **fields)


def find_tools(search: Sequence[str] = TOOL_DIRS) -> dict[str, Path]:
    """Paths of the programs adaptation runs; one error naming every missing one and its package."""
    found, missing = {}, []
    for tool, package in TOOLS.items():
        located = shutil.which(tool) or next(
            (str(Path(d) / tool) for d in search if os.access(Path(d) / tool, os.X_OK)), None)
        if located is None:
            missing.append(f"{tool} ({package})")
        else:
            found[tool] = Path(located)
    if missing:
        raise AdaptationToolsMissingError(
            f"acoustic-model adaptation needs {', '.join(missing)}; install with: {INSTALL_HINT}")
    return found


def transcript_words(text: str) -> list[str]:
    return text.lower().split()


def check_transcripts(recordings: Sequence[Recording], dictionary: Path) -> None:
    """Every word of every transcript must have a pronunciation; name the ones that do not."""
    known = dictionary_words(dictionary)
    unknown = sorted({w for r in recordings for w in transcript_words(r.text) if w not in known})
    if unknown:
        raise AdaptationError(
            f"words without a pronunciation in {dictionary.name}: {', '.join(unknown)}; "
            "reword those transcripts or drop the recordings")


def feature_params(path: Path) -> dict[str, str]:
    """The model's feat.params as {"-feat": "1s_c_d_dd", ...}: bw must compute features likewise."""
    params = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0].startswith("-"):
            params[parts[0]] = parts[1]
    return params


def _run(tool: Path, args: list[str], log: Path, timeout: float) -> None:
    """Run one SphinxTrain step; on failure an error with the last lines of its log."""
    with open(log, "w", encoding="utf-8") as out:
        try:
            done = subprocess.run([str(tool), *args], stdout=out, stderr=subprocess.STDOUT, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AdaptationError(f"{tool.name} did not finish in {timeout:.0f} s") from None
    if done.returncode != 0:
        lines = [ln for ln in log.read_text(encoding="utf-8", errors="replace").splitlines()
                 if "ERROR" in ln or "FATAL" in ln][-3:]
        raise AdaptationError(f"{tool.name} failed (exit {done.returncode}): " + " | ".join(lines))


def adapt_acoustic_model(
    recordings: Sequence[Recording],
    out: Path,
    vocabulary: Vocabulary,
    config: PocketSphinxConfig = PocketSphinxConfig(),
    *,
    source: str = "",
    report: Callable[[str], None] = lambda message: None,
    tools: dict[str, Path] | None = None,
) -> AdaptedModel:
    """MAP-adapt the base model to `recordings` (positives: transcribed instructions) into `out`.

    Negatives among `recordings` (no expected relation) are not adapted on; they calibrate the
    rejection threshold. `out` must not exist or be an earlier adapted model (it is replaced
    only once the new one is complete).
    """
    tools = tools or find_tools()
    out = Path(out)
    if out.exists() and not (out / CARD).is_file():
        raise AdaptationError(f"{out} exists and is not an adapted acoustic model; choose a new --out")
    base = Path(config.acoustic_model) if config.acoustic_model else model_dir() / "en-us" / "en-us"
    if not (base / "sendump").is_file() and not (base / "mixture_weights").is_file():
        raise AdaptationError(f"{base}: no mixture weights (sendump or mixture_weights)")
    positives = [r for r in recordings if r.expected is not None and r.text.strip()]
    negatives = [r for r in recordings if r.expected is None]
    if len(positives) < MIN_UTTERANCES:
        raise AdaptationError(
            f"{len(positives)} transcribed instructions to adapt on; at least {MIN_UTTERANCES} are needed")
    dictionary = model_dir() / "en-us" / "cmudict-en-us.dict"
    check_transcripts(positives, dictionary)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="adapt-", dir=out.parent) as work_name:
        work = Path(work_name)
        report(f"reading {len(positives)} utterances")
        seconds = _write_utterances(positives, work, config.dither_seed)
        report("features (sphinx_fe)")
        warp = ["-warp_type", "inverse_linear", "-warp_params", f"{config.warp:g}"] if config.warp != 1.0 else []
        _run(tools["sphinx_fe"], ["-argfile", str(base / "feat.params"), "-samprate", "16000",
                                  "-c", str(work / "adapt.fileids"), "-di", str(work), "-do", str(work),
                                  "-ei", "raw", "-eo", "mfc", "-raw", "yes", "-input_endian", "little",
                                  "-dither", "no", *warp], work / "sphinx_fe.log", timeout=600)
        report("base model in SphinxTrain's formats")
        model_args = _sphinxtrain_model(base, work, tools)
        params = feature_params(base / "feat.params")
        report(f"counts over {seconds:.0f} s of speech (bw)")
        (work / "accum").mkdir()
        _run(tools["bw"], [*model_args,
                           *[a for key in ("-feat", "-svspec", "-cmn", "-agc", "-varnorm") if key in params
                             for a in (key, params[key])],
                           "-dictfn", str(dictionary), "-fdictfn", str(base / "noisedict"),
                           "-ctlfn", str(work / "adapt.fileids"), "-lsnfn", str(work / "adapt.transcription"),
                           "-cepdir", str(work), "-cepext", "mfc", "-accumdir", str(work / "accum")],
             work / "bw.log", timeout=max(600.0, 2.0 * seconds))
        report("MAP update (map_adapt)")
        model = work / "model"
        model.mkdir()
        _run(tools["map_adapt"], [*model_args, "-accumdir", str(work / "accum"),
                                  "-mapmeanfn", str(model / "means"), "-mapvarfn", str(model / "variances"),
                                  "-mapmixwfn", str(model / "mixture_weights"),
                                  "-maptmatfn", str(model / "transition_matrices")],
             work / "map_adapt.log", timeout=600)
        for name in ("mdef", "feat.params", "noisedict"):
            shutil.copy2(base / name, model / name)
        card = {
            "version": CARD_VERSION, "method": "map", "utterances": len(positives),
            "speech_seconds": round(seconds, 1), "warp": config.warp,
            "min_confidence": config.min_confidence, "calibration_negatives": 0,
            "created": datetime.date.today().isoformat(), "source": source, "base": str(base),
            "scope": SPEAKER_SPECIFIC,
        }
        (model / CARD).write_text(json.dumps(card, indent=2) + "\n", encoding="utf-8")
        if negatives:
            report(f"calibrating the rejection threshold on {len(negatives)} negatives")
            threshold = calibrate_threshold(AdaptedModel.load(model), negatives, vocabulary, MIN_THRESHOLD)
            card.update(min_confidence=threshold, calibration_negatives=len(negatives))
            (model / CARD).write_text(json.dumps(card, indent=2) + "\n", encoding="utf-8")
        if out.exists():
            shutil.rmtree(out)
        shutil.move(str(model), str(out))
    return AdaptedModel.load(out)


def _write_utterances(positives: Sequence[Recording], work: Path, dither_seed: int) -> float:
    """Raw PCM (dithered exactly as decoding does), the control file and the transcripts; seconds."""
    seconds = 0.0
    with open(work / "adapt.fileids", "w") as ids, open(work / "adapt.transcription", "w") as lsn:
        for k, recording in enumerate(positives):
            audio = read_wav(recording.path)
            seconds += audio.seconds
            (work / f"u{k:05d}.raw").write_bytes(dithered_pcm(audio, dither_seed))
            ids.write(f"u{k:05d}\n")
            lsn.write(f"<s> {' '.join(transcript_words(recording.text))} </s> (u{k:05d})\n")
    return seconds


def _sphinxtrain_model(base: Path, work: Path, tools: dict[str, Path]) -> list[str]:
    """The base model as SphinxTrain reads it (text mdef, float mixture weights), as arguments."""
    _run(tools["pocketsphinx_mdef_convert"], ["-text", str(base / "mdef"), str(work / "mdef.txt")],
         work / "mdef_convert.log", timeout=60)
    mixture_weights = base / "mixture_weights"
    if not mixture_weights.is_file():
        mixture_weights = work / "mixture_weights"
        write_s3_array(mixture_weights, read_sendump(base / "sendump"))
    model_type = {"ptm": ".ptm.", "cont": ".cont.", "semi": ".semi."}.get(
        feature_params(base / "feat.params").get("-model", "ptm"), ".ptm.")
    return ["-moddeffn", str(work / "mdef.txt"), "-ts2cbfn", model_type,
            "-meanfn", str(base / "means"), "-varfn", str(base / "variances"),
            "-mixwfn", str(mixture_weights), "-tmatfn", str(base / "transition_matrices")]


def calibrate_threshold(model: AdaptedModel, negatives: Sequence[Recording], vocabulary: Vocabulary,
                        floor: float) -> float:
    """The smallest threshold >= `floor` that rejects every negative (capped at MAX_THRESHOLD)."""
    recognizer = PocketSphinxRecognizer(vocabulary, replace(model.recognizer_config(), min_confidence=0.0))
    highest = max(recognizer.recognize(read_wav(r.path)).confidence for r in negatives)
    return round(min(MAX_THRESHOLD, max(floor, highest + THRESHOLD_MARGIN)), 4)


def card_json(model: AdaptedModel) -> dict:
    return {**asdict(model), "path": str(model.path)}
