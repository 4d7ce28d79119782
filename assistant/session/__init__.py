"""A session with the assistant: one world and one loaded model across instructions (`assistant session`).

`session` carries out each utterance (instructions, undo, again, stop, yes/no), `sources` says
where utterances come from (typed lines, the microphone, WAV files played as one), `speaker`
speaks the replies (espeak-ng), `log` keeps the durable session log, `chains` scores chains of
instructions as CALVIN does. The per-instruction work is the pipeline's (`assistant.pipeline.run`).
"""
