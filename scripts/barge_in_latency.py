"""How long "stop" takes to halt the arm in a --mic session: for docs/session.md.

    OMP_NUM_THREADS=1 python scripts/barge_in_latency.py --runs 5 > barge_in.json

Each run is a fresh default-scene session (oracle heatmaps) whose audio is `WavPlayback` in real
time, the world stepping in real time as `--mic` has it: "put the mug to the left of the plate"
(handed over), then "stop" (espeak-ng), cued to start `--gap` seconds after the arm's first motion.
Per run: the endpointer's end of the "stop" utterance (`Utterance.ended_at`, which is
`VadConfig.end_silence_seconds` after the last loud frame), when the moving arm first saw the
halt (`BargeIn.halted_at`), and the brake's simulated time until it held still (the halted
stage's message). Prints one JSON object with the per-run figures and their medians.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import sys
import tempfile
from dataclasses import replace
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--gap", type=float, default=0.3, help="silence before each clip, seconds (default 0.3)")
    args = parser.parse_args()

    from assistant.language.grammar import load_vocabulary
    from assistant.language.parser import Parser
    from assistant.pipeline.run import Workspace, default_scene, make_provider
    from assistant.session.barge_in import BargeIn
    from assistant.session.loop import converse
    from assistant.session.session import Session, SessionSettings
    from assistant.session.sources import AudioUtterances, WavPlayback
    from assistant.session.speaker import synthesize
    from assistant.speech.pocketsphinx_engine import PocketSphinxConfig, PocketSphinxRecognizer
    from assistant.speech.vad import VadConfig

    vocabulary = load_vocabulary()
    words = Parser(vocabulary)
    recognizer = PocketSphinxRecognizer(vocabulary, replace(PocketSphinxConfig(), min_confidence=0.0, min_speech_margin=-math.inf))
    runs = []
    with tempfile.TemporaryDirectory() as scratch:
        paths = [Path(scratch) / "instruction.wav", Path(scratch) / "stop.wav"]
        synthesize("put the mug to the left of the plate", paths[0])
        synthesize("stop", paths[1])
        for run in range(args.runs):
            with Workspace(default_scene(), "default", "panda") as workspace:
                workspace.world.realtime = True
                provider, _ = make_provider("oracle", workspace.world)
                playback = WavPlayback(paths, gap=args.gap, realtime=True, seed=run)
                listener = BargeIn(AudioUtterances(playback, "wav playback"), recognizer, words)
                playback.cues[1] = listener.moving
                session = Session(workspace, SessionSettings(heatmaps="oracle", seed=run), provider, words,
                                  listener.recognizer, halt=listener.halt_requested)
                for record in converse(session, listener):
                    if record["step"] != 1:
                        continue
                    heard = [h for h in listener.heard if h.action == "halt"]
                    halted = [s for s in record.get("trial", {}).get("stages", []) if s["status"] == "halted"]
                    entry = {"run": run, "status": record["status"], "reply": record["reply"],
                             "heard": [h.transcript for h in listener.heard]}
                    if heard and halted and listener.halted_at is not None:
                        still = float(re.search(r"still ([0-9.]+) s", halted[0]["message"]).group(1))
                        entry.update(stage=halted[0]["stage"],
                                     endpoint_to_halt_seen_s=round(listener.halted_at - heard[0].ended_at, 3),
                                     decode_s=round(heard[0].decoded_at - heard[0].ended_at, 3),
                                     brake_sim_s=still,
                                     endpoint_to_holding_s=round(listener.halted_at - heard[0].ended_at + still, 3))
                    runs.append(entry)
                    print(json.dumps(entry), file=sys.stderr)
                listener.close()
    timed = [r for r in runs if "endpoint_to_holding_s" in r]
    report = {"runs": runs, "halted": len(timed), "of": len(runs),
              "end_silence_s": VadConfig().end_silence_seconds, "cpus": os.cpu_count(),
              "load_average": round(os.getloadavg()[0], 2)}
    for key in ("endpoint_to_halt_seen_s", "decode_s", "brake_sim_s", "endpoint_to_holding_s"):
        if timed:
            report[f"median_{key}"] = round(statistics.median(r[key] for r in timed), 3)
    if timed:
        report["median_end_of_speech_to_holding_s"] = round(report["median_endpoint_to_holding_s"]
                                                            + VadConfig().end_silence_seconds, 3)
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
