"""Speech front end: audio sources (WAV, microphone), recognizers (PocketSphinx, Vosk), endpointing."""
