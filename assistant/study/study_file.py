"""Study files: a scripted user study, participant by participant, trial by trial (JSON).

Format "assistant-study/1":

```json
{
  "format": "assistant-study/1",
  "made_by": {"command": "assistant study make ...", "seed": 7, "gripper_width": 0.08},
  "sensor": {"depth_noise": "kinect", "camera_calibration_error": "typical"},
  "scene_knowledge": "perceived",
  "participants": [
    {"id": "P01", "voice": {"name": "en-us+m3", "speed": 155, "pitch": 50},
     "trials": [
       {"index": 0, "seed": 100, "relation": "left", "subject": "duck", "reference": "box",
        "text": "could you put the rubber duck left of the box",
        "scene": {"format": "assistant-scene/1", "objects": [...], "held": "duck", ...}}
     ]}
  ]
}
```

* `voice` (optional): espeak-ng voice, speed (words per minute) and pitch (0..99) used when a
  replay synthesizes the participant's phrasing (`--speech audio`).
* `sensor` (optional; absent in older files: a perfect sensor): the sensor model the assistant
  perceives every trial through, spelled as `--depth-noise` and `--camera-calibration-error`
  (`assistant.scene.sensing.SensorSettings`); each trial's `seed` seeds its noise.
* `scene_knowledge` (optional; absent in older files: `perceived`): what the decisions know of
  each trial's scene, spelled as `--scene-knowledge`: `perceived` (the camera's scene model) or
  `oracle` (the simulator's exact geometry, an upper bound; `assistant.pipeline.scene_knowledge`).
* `subject_start` (optional; absent in older files and in `study make` without `--pick`:
  `gripper`): where each trial's subject starts. `gripper`: it is handed over, the trial's
  `scene` holds it (`held`); `table`: it stands among the scene's objects, nothing is held, and a
  replay picks it before placing it (`study make --pick`).
* each trial's `scene` is a scene file (see `assistant.scene.scene_file`) whose `held` is the
  subject (or, with `subject_start` "table", which has the subject on the table); `seed` seeds the
  placement draw; `text` is how the participant phrased it.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from assistant.errors import UsageError
from assistant.pipeline.scene_knowledge import SCENE_KNOWLEDGE_CHOICES
from assistant.relation import Relation
from assistant.scene.scene_file import SceneSpec, check_robot_clearance, parse_scene
from assistant.scene.sensing import SensorSettings
from assistant.speech.synthesis import Voice

STUDY_FORMAT = "assistant-study/1"
SUBJECT_STARTS = ("gripper", "table")
"""Where a study's subjects start: handed to the gripper (the paper's protocol) or standing on the table."""


class StudyFileError(UsageError):
    """A study file that cannot be read or has a malformed field (the message names it)."""


@dataclass(frozen=True)
class StudyTrial:
    index: int
    seed: int
    relation: Relation
    subject: str
    reference: str
    text: str
    scene: SceneSpec

    def to_json(self) -> dict[str, Any]:
        return {"index": self.index, "seed": self.seed, "relation": self.relation.value, "subject": self.subject,
                "reference": self.reference, "text": self.text, "scene": self.scene.to_json()}


@dataclass(frozen=True)
class Participant:
    id: str
    trials: tuple[StudyTrial, ...]
    voice: Voice | None = None

    def to_json(self) -> dict[str, Any]:
        data: dict[str, Any] = {"id": self.id}
        if self.voice is not None:
            data["voice"] = self.voice.to_json()
        data["trials"] = [t.to_json() for t in self.trials]
        return data


@dataclass(frozen=True)
class Study:
    participants: tuple[Participant, ...]
    made_by: dict[str, Any]
    sensor: SensorSettings = SensorSettings()
    scene_knowledge: str = "perceived"
    """`--scene-knowledge` of every trial: "perceived" (default) or "oracle" (an upper bound)."""
    subject_start: str = "gripper"
    """Where every trial's subject starts (`SUBJECT_STARTS`): "gripper" (handed over) or "table" (picked first)."""

    def to_json(self) -> dict[str, Any]:
        data = {"format": STUDY_FORMAT, "made_by": self.made_by, "sensor": self.sensor.to_json(),
                "scene_knowledge": self.scene_knowledge}
        if self.subject_start != "gripper":  # absent otherwise: a default study's file is what it was
            data["subject_start"] = self.subject_start
        return {**data, "participants": [p.to_json() for p in self.participants]}

    def to_text(self) -> str:
        """Stable JSON text (one trial per line is not needed; indent keeps diffs readable)."""
        return json.dumps(self.to_json(), indent=1) + "\n"

    def digest(self) -> str:
        """A short fingerprint of the trials, so a replay folder refuses to mix two studies."""
        trials = [[p.id, [t.to_json() for t in p.trials]] for p in self.participants]
        return hashlib.sha256(json.dumps(trials, sort_keys=True).encode()).hexdigest()[:16]

    def trials(self) -> list[tuple[Participant, StudyTrial]]:
        return [(p, t) for p in self.participants for t in p.trials]


def parse_study(data: Any, where: str = "study file") -> Study:
    if not isinstance(data, dict) or data.get("format") != STUDY_FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise StudyFileError(f"{where}: format {found!r} is not {STUDY_FORMAT}; make one with `assistant study make`")
    participants = []
    seen: set[str] = set()
    start = data.get("subject_start", "gripper")
    if start not in SUBJECT_STARTS:
        raise StudyFileError(f"{where}: subject_start {str(start)[:40]!r}: choose one of {', '.join(SUBJECT_STARTS)}")
    if not isinstance(data.get("participants") or [], list):
        raise StudyFileError(f"{where}: field 'participants' must be a list of participants")
    if not isinstance(data.get("made_by") or {}, dict):
        raise StudyFileError(f"{where}: field 'made_by' must be an object (command, seed, ...)")
    for p_number, p in enumerate(data.get("participants") or []):
        here = f"{where}: participants[{p_number}]"
        try:
            pid = str(p["id"])
            if pid in seen:
                raise StudyFileError(f"{here}: participant id {pid!r} appears twice")
            seen.add(pid)
            voice = None
            if p.get("voice"):
                voice = Voice(_text(p["voice"]["name"], f"{here}.voice.name"),
                              _integer(p["voice"]["speed"], f"{here}.voice.speed", *VOICE_SPEED, "words per minute"),
                              _integer(p["voice"]["pitch"], f"{here}.voice.pitch", *VOICE_PITCH))
            trials = []
            if not isinstance(p["trials"], list):
                raise StudyFileError(f"{here}.trials must be a list of trials")
            for t_number, t in enumerate(p["trials"]):
                there = f"{here}.trials[{t_number}]"
                try:
                    relation = Relation.parse(t["relation"])
                except ValueError as error:
                    raise StudyFileError(f"{there}: {error}") from None
                scene = parse_scene(t["scene"], where=f"{there}.scene")
                check_robot_clearance(scene, where=f"{there}.scene")  # a robot works in every study scene
                subject = _text(t["subject"], f"{there}.subject")
                if start == "table":
                    _check_on_table(scene, subject, f"{there}.scene")
                trials.append(StudyTrial(_integer(t["index"], f"{there}.index", 0, MAX_INTEGER),
                                         _integer(t.get("seed", 0), f"{there}.seed", 0, MAX_INTEGER), relation,
                                         subject, _text(t["reference"], f"{there}.reference"),
                                         _text(t["text"], f"{there}.text", MAX_TEXT), scene))
            if len({t.index for t in trials}) != len(trials):
                raise StudyFileError(f"{here}: trial indices repeat")
        except (KeyError, TypeError) as error:
            raise StudyFileError(f"{here}: missing or malformed field {error}") from None
        participants.append(Participant(pid, tuple(trials), voice))
    if not participants:
        raise StudyFileError(f"{where}: no participants")
    try:
        sensor = SensorSettings.from_json(data.get("sensor"), where=f"{where}: sensor")
    except UsageError as error:
        raise StudyFileError(str(error)) from None
    knowledge = data.get("scene_knowledge", "perceived")
    if knowledge not in SCENE_KNOWLEDGE_CHOICES:
        raise StudyFileError(f"{where}: scene_knowledge {knowledge!r}: choose one of {', '.join(SCENE_KNOWLEDGE_CHOICES)}")
    return Study(tuple(participants), dict(data.get("made_by") or {}), sensor, knowledge, start)


def _check_on_table(scene: SceneSpec, subject: str, where: str) -> None:
    """A trial of a study whose subjects start on the table: the subject stands in the scene, nothing is held."""
    if scene.held is not None:
        raise StudyFileError(f"{where}: holds the {scene.held}, but the study's subject_start is \"table\"; drop "
                             "the scene's \"held\" or the study's subject_start")
    if subject not in [o.name for o in scene.objects]:
        raise StudyFileError(f"{where}: no {subject} on the table, but the study's subject_start is \"table\"; "
                             f"put the {subject} among the scene's objects or drop the study's subject_start")


VOICE_SPEED = (80, 450)
"""espeak-ng's range of speeds, words per minute."""
VOICE_PITCH = (0, 99)
MAX_INTEGER = 2**32 - 1
"""Largest trial index or seed (NumPy seeds are 32-bit words)."""
MAX_TEXT = 1000
"""Longest phrasing, characters (a spoken instruction is a sentence)."""


def _integer(value: Any, field_name: str, low: int, high: int, unit: str = "") -> int:
    """A whole number in low..high (JSON 3.0 counts, "3" and true do not), or a StudyFileError naming the field."""
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
            or value != int(value)):
        raise StudyFileError(f"{field_name} must be a whole number, got {str(value)[:40]!r}")
    if not low <= value <= high:
        raise StudyFileError(f"{field_name} is {value}; give a whole number in {low}..{high}{' ' + unit if unit else ''}")
    return int(value)


def _text(value: Any, field_name: str, longest: int = 100) -> str:
    if not isinstance(value, str) or not value.strip():
        raise StudyFileError(f"{field_name} must be a non-empty string")
    if len(value) > longest:
        raise StudyFileError(f"{field_name} is {len(value)} characters long; at most {longest} are read")
    return value


def load_study(path: Path) -> Study:
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise StudyFileError(f"study file {path} not found; make one with `assistant study make --out {path}`") from None
    except json.JSONDecodeError as error:
        raise StudyFileError(f"{path}: not JSON ({error})") from None
    except RecursionError:
        raise StudyFileError(f"{path}: the JSON is nested too deeply to be a study file") from None
    except UnicodeDecodeError:
        raise StudyFileError(f"{path}: not a text file; give a study file from `assistant study make`") from None
    except OSError as error:
        raise StudyFileError(f"cannot read study file {path} ({error.strerror}); give a study file from "
                             "`assistant study make`") from None
    return parse_study(data, where=str(path))
