"""The record of one instruction carried out (or not): what `assistant run --json` prints."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from assistant.language.instruction import Instruction
from assistant.scene.rating import Rating
from assistant.stages import StageOutcome

TRIAL_FORMAT = "assistant-trial/1"


@dataclass(frozen=True)
class Trial:
    """Everything about one instruction: slots, chosen place, per-stage outcomes, the rating."""

    instruction: Instruction
    robot: str
    heatmaps: str
    scene: str
    """Where the scene came from: a file path, "seed N", or "default"."""
    pixel: tuple[int, int] | None
    target: tuple[float, float, float] | None
    attempts: int
    """How many feasible drawn candidates were tried, those refused for the way home included."""
    stages: tuple[StageOutcome, ...]
    """Every stage that ran, in order: the pipeline's and each attempted place's (`assistant.stages`)."""
    rating: Rating | None
    status: str = "ok"
    """How it ended: "ok", the failing stage status of the last attempt (no_path, ...), or
    "wrong_relation" when the arm finished but the rater says the relation does not hold."""
    transcript: str | None = None
    final_position: tuple[float, float, float] | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)
    sensor: dict[str, str] | None = None
    """The sensor model perceived through (`SensorSettings.to_json`); None: not recorded."""
    scene_knowledge: str | None = None
    """"perceived" (decided from the camera) or "oracle" (the simulator's exact geometry: an upper bound)."""

    def with_rating(self, rating: Rating) -> "Trial":
        """The same trial judged by another rater (e.g. the person at the keyboard)."""
        status = self.status
        if status in ("ok", "wrong_relation"):  # the arm finished: the rater's verdict decides
            status = "ok" if rating.success else "wrong_relation"
        return replace(self, rating=rating, status=status)

    @property
    def success(self) -> bool:
        return self.rating is not None and self.rating.success

    @property
    def seconds(self) -> float:
        return float(sum(s.seconds for s in self.stages))

    def to_json(self) -> dict:
        return {
            "format": TRIAL_FORMAT,
            "text": self.instruction.text,
            "transcript": self.transcript,
            "subject": self.instruction.subject,
            "reference": self.instruction.reference,
            "relation": self.instruction.relation.value,
            "robot": self.robot,
            "heatmaps": self.heatmaps,
            "scene": self.scene,
            "pixel": list(self.pixel) if self.pixel is not None else None,
            "target": [round(v, 4) for v in self.target] if self.target is not None else None,
            "final_position": [round(v, 4) for v in self.final_position] if self.final_position is not None else None,
            "attempts": self.attempts,
            "status": self.status,
            "success": self.success,
            "likert": self.rating.likert if self.rating is not None else None,
            "rating": self.rating.to_json() if self.rating is not None else None,
            "stages": [s.to_json() for s in self.stages],
            "seconds": round(self.seconds, 3),
            "notes": list(self.notes),
            "sensor": self.sensor,
            "scene_knowledge": self.scene_knowledge,
        }
