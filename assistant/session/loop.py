"""The session loop: one step per utterance, each written to the log as it begins and ends.

    for record in converse(session, TextSource(lines, "script"), log):    # typed: no thread, no cost
        ...
    for record in converse(session, BargeIn(AudioUtterances(MicrophoneStream()), recognizer, parser), log):
        ...                                   # spoken: "stop" heard while a step runs halts its arm

With a `BargeIn` source each step runs inside `BargeIn.step` (the listener decodes what is heard
meanwhile, and "stop" or "cancel" halts the arm), and what was heard during the step is added to
its record as `heard_during_step` (`HeardDuringStep.to_json`: transcript, what became of it, decode
time).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import nullcontext

from assistant.session.barge_in import BargeIn
from assistant.session.log import SessionLog
from assistant.session.session import Session
from assistant.session.sources import Utterance


def converse(session: Session, source: Iterable[Utterance], log: SessionLog | None = None) -> Iterator[dict]:
    """Handle each utterance of `source` as one step of `session`; yields each step's record once it is logged."""
    listener = source if isinstance(source, BargeIn) else None
    for utterance in source:
        step = session.step + 1
        if log is not None:
            log.begin(step, utterance.text or utterance.where)
        with listener.step(session.listening_context()) if listener is not None else nullcontext():
            record = session.handle(utterance)
        if listener is not None and listener.heard:
            record["heard_during_step"] = [item.to_json() for item in listener.heard]
        if log is not None:
            log.end(step, record)
        yield record
