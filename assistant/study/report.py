"""`assistant study report`: the paper's Table IV and Fig. 7 from a replay's trial log.

Statistics (documented choices):

* success rate per relation = successful trials / trials of that relation; "mean" is over all
  trials (with balanced relations it equals the mean of the per-relation rates to within rounding);
* Likert: a trial where nothing was placed (speech, parsing, no reachable place) has no rating
  in the log; the report counts it as 1, the bottom of the scale (the participant got nothing),
  so failures before the arm moves cannot raise the mean;
* 95 % confidence interval of a Likert mean: Student's t, mean +- t(0.975, n-1) * s / sqrt(n),
  with s the sample standard deviation (ddof 1); undefined (null) for fewer than two trials;
* failure breakdown: the `failure_stage` of every failed trial (see `assistant.study.records`);
* pick (trials whose subject started on the table, `study make --pick`): pick success = trials
  picked (lifted, still in the hand) / trials whose pick ran (those that failed earlier, at speech
  or perception, never tried it); placed = successful trials / trials picked (the placement's own
  rate, after a good pick); success above stays over all trials.

The paper's numbers (Mees et al., ICRA 2020, Table IV and Sec. V-D; PR2, 11 participants x 20
instructions) are printed next to ours. The paper reports only the overall Likert mean (8.1), not
per-relation Likert means, so those cells are empty.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from assistant.relation import Relation
from assistant.study.records import FAILURE_STAGES, PICK_FAILURES, RecordError, TrialRecord

PAPER_SUCCESS = {Relation.INSIDE: 0.84, Relation.LEFT: 0.87, Relation.RIGHT: 0.95, Relation.IN_FRONT: 0.84,
                 Relation.BEHIND: 0.80, Relation.ON_TOP: 0.79}
PAPER_SUCCESS_MEAN = 0.84
PAPER_LIKERT_MEAN = 8.1
MISSING_LIKERT = 1


@dataclass(frozen=True)
class MeanCI:
    mean: float
    low: float | None
    high: float | None
    n: int

    def to_json(self) -> dict:
        r = lambda v: None if v is None or math.isnan(v) else round(float(v), 4)  # noqa: E731
        return {"mean": r(self.mean), "ci95": [r(self.low), r(self.high)] if self.low is not None else None, "n": self.n}


def mean_ci(values: list[float], level: float = 0.95) -> MeanCI:
    """Mean with a Student-t confidence interval (None bounds for n < 2)."""
    n = len(values)
    if n == 0:
        return MeanCI(float("nan"), None, None, 0)
    mean = float(np.mean(values))
    if n < 2:
        return MeanCI(mean, None, None, n)
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * float(np.std(values, ddof=1)) / math.sqrt(n)
    return MeanCI(mean, mean - half, mean + half, n)


@dataclass(frozen=True)
class RelationRow:
    relation: Relation
    trials: int
    successes: int
    likert: MeanCI

    @property
    def success(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")


@dataclass(frozen=True)
class PickSummary:
    """How the picks of the trials whose subject started on the table went."""

    trials: int
    """Trials whose subject started on the table."""
    tried: int
    """Of those, trials whose pick ran (the others failed before: speech, parsing, perception, ...)."""
    picked: int
    placed: int
    """Trials picked and then placed successfully."""

    @property
    def success(self) -> float:
        return self.picked / self.tried if self.tried else float("nan")

    @property
    def placed_after_pick(self) -> float:
        return self.placed / self.picked if self.picked else float("nan")

    def to_json(self) -> dict:
        r = lambda v: None if math.isnan(v) else round(v, 4)  # noqa: E731
        return {"trials": self.trials, "tried": self.tried, "picked": self.picked, "pick_success": r(self.success),
                "placed": self.placed, "placement_success_after_pick": r(self.placed_after_pick)}

    def to_text(self) -> str:
        def rate(k: int, n: int) -> str:
            return f"{k}/{n} ({k / n:.2f})" if n else f"{k}/{n}"

        return (f"pick (subject on the table, {self.trials} trials): picked {rate(self.picked, self.tried)} of "
                f"the picks tried; placed as asked {rate(self.placed, self.picked)} of those picked")


def summarize_picks(records: list[TrialRecord] | tuple[TrialRecord, ...]) -> PickSummary | None:
    """The picks of the records whose subject started on the table; None when there are none."""
    table = [r for r in records if r.subject_start == "table"]
    if not table:
        return None
    picked = [r for r in table if r.picked]
    return PickSummary(len(table), sum(r.pick_tried for r in table), len(picked), sum(r.success for r in picked))


@dataclass(frozen=True)
class StudyReport:
    rows: tuple[RelationRow, ...]
    trials: int
    successes: int
    likert: MeanCI
    failures: dict[str, int]
    participants: int
    robots: tuple[str, ...]
    heatmaps: tuple[str, ...]
    speech: tuple[str, ...]
    speech_repeats: int
    pick: PickSummary | None = None
    """The picks, when subjects started on the table; None for a study whose subjects were handed over."""

    @property
    def success(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")

    def to_json(self) -> dict:
        data = self._to_json()
        if self.pick is not None:  # absent otherwise: a handed-over study's report is what it was
            data["pick"] = self.pick.to_json()
        return data

    def _to_json(self) -> dict:
        return {
            "trials": self.trials, "participants": self.participants, "robots": list(self.robots),
            "heatmaps": list(self.heatmaps), "speech": list(self.speech),
            "success": round(self.success, 4), "likert": self.likert.to_json(),
            "per_relation": {row.relation.value: {"trials": row.trials, "success": round(row.success, 4),
                                                  "likert": row.likert.to_json(),
                                                  "paper_success": PAPER_SUCCESS[row.relation]}
                             for row in self.rows},
            "failures": self.failures, "speech_repeats": self.speech_repeats,
            "paper": {"success": PAPER_SUCCESS_MEAN, "likert": PAPER_LIKERT_MEAN,
                      "per_relation_success": {r.value: v for r, v in PAPER_SUCCESS.items()}},
            "likert_missing_counted_as": MISSING_LIKERT, "ci": "Student t, 95 %",
        }

    def to_markdown(self) -> str:
        def ci(m: MeanCI) -> str:
            if math.isnan(m.mean):
                return "-"
            return f"{m.mean:.1f} [{m.low:.1f}, {m.high:.1f}]" if m.low is not None else f"{m.mean:.1f}"

        lines = [f"{self.trials} trials, {self.participants} participants; robot {', '.join(self.robots)}, "
                 f"heatmaps {', '.join(self.heatmaps)}, speech {', '.join(self.speech)}",
                 "", "| relation | trials | success | paper | Likert (95 % CI) |", "|---|---|---|---|---|"]
        for row in self.rows:
            lines.append(f"| {row.relation.phrase} | {row.trials} | {row.success:.2f} | {PAPER_SUCCESS[row.relation]:.2f} "
                         f"| {ci(row.likert)} |")
        lines.append(f"| **mean** | {self.trials} | {self.success:.2f} | {PAPER_SUCCESS_MEAN:.2f} | {ci(self.likert)} "
                     f"(paper {PAPER_LIKERT_MEAN}) |")
        if self.pick is not None:
            lines += ["", self.pick.to_text()]
        lines += ["", "| failure stage | trials |", "|---|---|"]
        lines += [f"| {stage} | {self.failures[stage]} |" for stage in FAILURE_STAGES
                  if self.pick is not None or stage not in PICK_FAILURES]  # the pick's rows when there were picks
        lines.append(f"\nspeech repeats (instructions said again): {self.speech_repeats}")
        return "\n".join(lines)


def likert_value(record: TrialRecord) -> int:
    return record.likert if record.likert is not None else MISSING_LIKERT


def summarize(records: list[TrialRecord] | tuple[TrialRecord, ...]) -> StudyReport:
    """The report of a log; a log holding a (participant, trial) twice is refused, naming the keys.

    Counting a trial twice would inflate the number of trials and narrow every confidence interval
    (two replays once wrote into one folder at the same time).
    """
    keys = Counter(r.key for r in records)
    twice = sorted(key for key, count in keys.items() if count > 1)
    if twice:
        shown = ", ".join(f"{p} trial {t}" for p, t in twice[:5]) + (f" and {len(twice) - 5} more" if len(twice) > 5 else "")
        raise RecordError(f"the log holds {len(twice)} trial(s) more than once ({shown}); keep one record per "
                          "(participant, trial), e.g. replay again into a new folder")
    rows = []
    for relation in Relation:
        mine = [r for r in records if r.relation == relation.value]
        rows.append(RelationRow(relation, len(mine), sum(r.success for r in mine), mean_ci([likert_value(r) for r in mine])))
    failures = Counter(r.failure_stage for r in records if not r.success)
    return StudyReport(
        rows=tuple(rows), trials=len(records), successes=sum(r.success for r in records),
        likert=mean_ci([likert_value(r) for r in records]),
        failures={stage: failures.get(stage, 0) for stage in FAILURE_STAGES},
        participants=len({r.participant for r in records}), robots=tuple(sorted({r.robot for r in records})),
        heatmaps=tuple(sorted({r.heatmaps for r in records})), speech=tuple(sorted({r.speech_mode for r in records})),
        speech_repeats=sum(max(len(r.speech_tries) - 1, 0) for r in records), pick=summarize_picks(records),
    )


def write_figure(report: StudyReport, path: Path) -> Path:
    """Fig. 7 of the paper: mean Likert per relation with 95 % CI error bars, and success rate per relation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [row.relation.phrase for row in report.rows]
    x = np.arange(len(labels))
    means = [row.likert.mean for row in report.rows]
    errors = np.array([[row.likert.mean - row.likert.low if row.likert.low is not None else 0 for row in report.rows],
                       [row.likert.high - row.likert.mean if row.likert.high is not None else 0 for row in report.rows]])
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
    left.bar(x, means, yerr=errors, capsize=4, color="#4c78a8")
    left.axhline(PAPER_LIKERT_MEAN, color="#e45756", linestyle="--", label=f"paper mean {PAPER_LIKERT_MEAN}")
    left.set_xticks(x, labels, rotation=25)
    left.set_ylim(0, 10.5)
    left.set_ylabel("Likert (1-10), mean and 95 % CI")
    left.legend(loc="lower right")
    width = 0.38
    right.bar(x - width / 2, [row.success for row in report.rows], width, label="this replay", color="#4c78a8")
    right.bar(x + width / 2, [PAPER_SUCCESS[row.relation] for row in report.rows], width, label="paper (PR2)",
              color="#bab0ac")
    right.set_xticks(x, labels, rotation=25)
    right.set_ylim(0, 1.05)
    right.set_ylabel("success rate")
    right.legend(loc="lower right")
    fig.suptitle(f"User-study replay: {report.trials} trials, success {report.success:.2f}, "
                 f"Likert {report.likert.mean:.1f}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
