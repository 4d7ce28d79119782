"""The word sequences a JSGF grammar allows, as a graph a decoder can walk one word at a time.

Reads the subset of JSGF that `assistant.language.grammar` writes: one public rule, rule references,
sequences, alternatives `|`, groups `( )` and optional groups `[ ]`. Used by the Whisper engine to
constrain its decoding to the same phrases PocketSphinx listens for.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from assistant.speech.errors import EngineUnavailableError

_TOKEN = re.compile(r"<[^>]+>|[()\[\]|]|[^\s()\[\]|<>;]+")


@dataclass
class WordGraph:
    """A nondeterministic word automaton: `edges[state]` lists (word, next state, rule: the innermost rule the
    word is written in, e.g. "subject" or "verb"); `empty[state]` the states reached without a word. State 0
    starts; `final` accepts. A walk is a frozenset of states (closed over the empty moves), so a decoder needs
    no determinised copy of a large grammar."""

    edges: list[list[tuple[str, int, str]]] = field(default_factory=list)
    empty: list[list[int]] = field(default_factory=list)
    final: int = -1

    def new_state(self) -> int:
        self.edges.append([])
        self.empty.append([])
        return len(self.edges) - 1

    def closure(self, states: frozenset[int] | set[int]) -> frozenset[int]:
        stack, seen = list(states), set(states)
        while stack:
            for nxt in self.empty[stack.pop()]:
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append(nxt)
        return frozenset(seen)

    @property
    def start(self) -> frozenset[int]:
        return self.closure({0})

    def next_words(self, walk: frozenset[int]) -> set[str]:
        return {word for state in walk for word, _, _ in self.edges[state]}

    def next_entries(self, walk: frozenset[int]) -> set[tuple[str, str]]:
        """The (word, rule) pairs that may come next."""
        return {(word, rule) for state in walk for word, _, rule in self.edges[state]}

    def advance(self, walk: frozenset[int], word: str, rule: str | None = None) -> frozenset[int]:
        """The walk after `word` (None rule: in any rule that allows it)."""
        return self.closure({nxt for state in walk for w, nxt, r in self.edges[state]
                             if w == word and (rule is None or r == rule)})

    def accepts(self, walk: frozenset[int]) -> bool:
        return self.final in walk

    def allows(self, words: list[str] | tuple[str, ...]) -> bool:
        walk = self.start
        for word in words:
            walk = self.advance(walk, word)
            if not walk:
                return False
        return self.accepts(walk)


def compile_word_graph(jsgf: str) -> WordGraph:
    """The graph of the grammar's public rule; a grammar outside the supported subset is an error."""
    rules: dict[str, list[str]] = {}
    public = None
    for statement in jsgf.split(";"):
        statement = statement.strip()
        match = re.match(r"(public\s+)?<([^>]+)>\s*=\s*(.*)$", statement, re.S)
        if not match:
            continue
        rules[match.group(2)] = _TOKEN.findall(match.group(3))
        if match.group(1):
            public = match.group(2)
    if public is None:
        raise EngineUnavailableError("the grammar has no public rule")
    graph = WordGraph()
    start, end = graph.new_state(), graph.new_state()
    _expand(graph, rules, rules[public], start, end, public, depth=0)
    graph.final = end
    return graph


def _expand(graph: WordGraph, rules: dict[str, list[str]], tokens: list[str], start: int, end: int, rule: str,
            depth: int) -> None:
    """Add the paths of `tokens` (alternatives of sequences, written in `rule`) from `start` to `end`."""
    if depth > 50:
        raise EngineUnavailableError("the grammar's rules refer to each other in a loop")
    for alternative in _split(tokens, "|"):
        state = start
        items = _items(alternative)
        for i, item in enumerate(items):
            target = end if i == len(items) - 1 else graph.new_state()
            kind, body = item
            if kind == "word":
                graph.edges[state].append((body[0], target, rule))
            elif kind == "rule":
                name = body[0][1:-1]
                if name not in rules:
                    raise EngineUnavailableError(f"the grammar refers to an undefined rule <{name}>")
                _expand(graph, rules, rules[name], state, target, name, depth + 1)
            else:  # a group; optional ones may also be skipped
                _expand(graph, rules, body, state, target, rule, depth + 1)
                if kind == "optional":
                    graph.empty[state].append(target)
            state = target
        if not items:
            graph.empty[start].append(end)


def _split(tokens: list[str], separator: str) -> list[list[str]]:
    """Split at `separator` outside brackets."""
    parts, current, depth = [], [], 0
    for token in tokens:
        if token in "([":
            depth += 1
        elif token in ")]":
            depth -= 1
        if token == separator and depth == 0:
            parts.append(current)
            current = []
        else:
            current.append(token)
    parts.append(current)
    return parts


def _items(tokens: list[str]) -> list[tuple[str, list[str]]]:
    """A sequence's items: ("word", [w]), ("rule", [<r>]), ("group" or "optional", inner tokens)."""
    items, i = [], 0
    while i < len(tokens):
        token = tokens[i]
        if token in "([":
            depth, j = 0, i
            while True:
                if tokens[j] in "([":
                    depth += 1
                elif tokens[j] in ")]":
                    depth -= 1
                    if depth == 0:
                        break
                j += 1
                if j == len(tokens):
                    raise EngineUnavailableError("the grammar has an unclosed bracket")
            items.append(("optional" if token == "[" else "group", tokens[i + 1:j]))
            i = j + 1
        elif token.startswith("<"):
            items.append(("rule", [token]))
            i += 1
        else:
            items.append(("word", [token]))
            i += 1
    return items
