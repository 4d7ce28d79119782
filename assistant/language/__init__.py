"""Language front end: the vocabulary in grammar/, its compiled forms, and the instruction parser."""

from assistant.language.grammar import Vocabulary, load_vocabulary
from assistant.language.instruction import Instruction
from assistant.language.parser import Parser

__all__ = ["Instruction", "Parser", "Vocabulary", "load_vocabulary"]
