"""Tokens of URScript, each with its 1-based line and column.

Newlines end statements, except inside brackets (a call or list may span
lines). `#` starts a comment; PolyScope's `$ n "label"` lines are comments
too. `p[` directly followed (no space) is the start of a pose literal.

One compiled pattern scans each line (`finditer`), so the time is linear in
the script's length with no per-character Python loop: a 10 MB script (the
size bound of issue #10) tokenizes in seconds.
"""
from __future__ import annotations

import enum
import re
from functools import partial
from itertools import islice
from typing import NamedTuple, Sequence

from compiler.errors import quoted
from compiler.sim.urscript.errors import URScriptSyntaxError

KEYWORDS = frozenset(
    {"def", "end", "if", "elif", "else", "while", "return", "global", "local", "and", "or", "not",
     "True", "False", "break", "continue", "halt", "thread", "sec", "run", "join", "kill"}
)
# Brackets, blocks, '-' and 'not' nested deeper than this are refused (here for brackets,
# in the parser for the rest): it bounds the parser's recursion (a few Python frames a
# level, under the interpreter's 1,000), so 10 MB of '(' is one syntax error, not a
# RecursionError nor 10 million tokens. Emitted scripts nest 2 deep.
MAX_NESTING = 100
# More tokens than this are refused: it bounds the memory (tokens and tree, about 150 bytes a
# token) of any script under 10 MB to a few hundred MB. A compiled 10 MB program of moves has 2.5
# million. A NUMBERS run is one token (its numbers take 8 bytes each in the tree, less than their
# text): a trajectory's data lines cost no more than the script itself, whatever its length. A run
# the parser has to split (a list that is not all numbers) counts its tokens again (`too_many`).
MAX_TOKENS = 4_000_000
# A longer literal is refused: it bounds int()/float() (and no emitted number comes near it).
MAX_NUMBER_CHARS = 100


class Tok(enum.Enum):
    NUMBER = "number"
    NUMBERS = "numbers"  # a run of number literals and commas: a whole line inside a list literal
    STRING = "string"
    NAME = "name"
    KEYWORD = "keyword"
    OP = "operator"
    POSE_OPEN = "'p['"
    NEWLINE = "end of line"
    EOF = "end of file"


class Token(NamedTuple):
    kind: Tok
    text: str
    line: int
    col: int


# Blanks, then one token; a group per kind. Numbers and names are ASCII (a digit such as
# '²' is an unexpected character, not a number int() cannot read). A number running into
# a letter, a digit or a bare exponent ('1e', '2x') is malformed; a quote the line does
# not close is an unterminated string; anything else is an unexpected character.
_TOKEN = re.compile(r"""[ \t]*(?:
    (?P<comment>\#.*)
  | (?P<number>(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)(?P<malformed>[eE][+-]?|[A-Za-z_])?
  | (?P<pose>p\[)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<string>"[^"\\]*(?:\\.[^"\\]*)*")
  | (?P<open>[(\[])
  | (?P<close>[)\]])
  | (?P<op>[=!<>]=|[-+*/%<>=,:])
  | (?P<unterminated>")
  | (?P<bad>.)
  | $
)""", re.VERBOSE)
_ESCAPE = re.compile(r"\\(.)")
# A line of number literals (each maybe negative) separated by commas, maybe ending with one: the data
# lines of a compiled trajectory. Inside a list literal it is one NUMBERS token (its text: the run
# without the last comma, which is an OP token of its own), read by the parser in one go; anything
# else on the line (a comment, a malformed number) and it is tokenized as usual.
_NUM = r"-?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
_LONG_NUMBER = re.compile(rf"[0-9.][0-9.eE+-]{{{MAX_NUMBER_CHARS}}}")  # a run's number over MAX_NUMBER_CHARS
_RUN = re.compile(rf"[ \t]*(?P<run>{_NUM}(?:[ \t]*,[ \t]*{_NUM})*)[ \t]*(?P<comma>,)?[ \t]*")


def too_many() -> str:
    """The message for a script over MAX_TOKENS."""
    return (f"the script has more than {MAX_TOKENS:,} tokens (a compiled 10 MB program has about "
            "2.5 million); split it")


def run_tokens(run: Token) -> list[Token]:
    """The NUMBER, '-' and ',' tokens a NUMBERS token stands for (as the general scan gives them)."""
    out = []
    for m in re.finditer(rf"-|,|{_NUM[2:]}", run.text):
        kind = Tok.OP if m.group() in "-," else Tok.NUMBER
        out.append(Token(kind, m.group(), run.line, run.col + m.start()))
    return out


def tokenize(source: str, path: str) -> list[Token]:
    """Split `source` into tokens; raises URScriptSyntaxError on a bad character, number or string."""
    return tokenize_lines(source.split("\n"), path)


def tokenize_lines(lines: Sequence[str], path: str) -> list[Token]:
    """`tokenize` of the source's lines (split at "\\n"), which the parser keeps for its messages."""
    tokens: list[Token] = []
    append = tokens.append
    depth = 0  # bracket nesting: newlines inside brackets are not statement ends
    lists = [False]  # per open bracket: is it a list literal's (not an index, call, group or pose)
    NUMBER, NAME, KEYWORD, OP = Tok.NUMBER, Tok.NAME, Tok.KEYWORD, Tok.OP
    too_deep = f"brackets nested more than {MAX_NESTING} deep; split the expression"
    token = partial(tuple.__new__, Token)  # Token(*fields) without NamedTuple's Python-level __new__

    def fail(msg: str, line: int, col: int) -> URScriptSyntaxError:
        return URScriptSyntaxError(msg, path=path, line=line, col=col, source_line=lines[line - 1])

    for lineno, raw in enumerate(lines, start=1):
        text = raw.rstrip("\r")
        if lists[-1]:  # first: a data line (never a '$' line), the commonest in a trajectory's script
            r = _RUN.fullmatch(text)
            if r is not None:
                run = r.group("run")
                # else as usual: it fails where it should
                if len(tokens) + 2 <= MAX_TOKENS and _LONG_NUMBER.search(run) is None:
                    append(token((Tok.NUMBERS, run, lineno, r.start("run") + 1)))
                    if r.group("comma") is not None:
                        append(token((OP, ",", lineno, r.start("comma") + 1)))
                    continue
        if text.lstrip().startswith("$"):
            continue
        for m in islice(_TOKEN.finditer(text), MAX_TOKENS + 1 - len(tokens)):
            kind = m.lastgroup  # most frequent first: numbers, operators, names
            if kind == "number":
                word = m.group(kind)
                if len(word) > MAX_NUMBER_CHARS:
                    raise fail(f"number literal {quoted(word, 40)} is longer than {MAX_NUMBER_CHARS} characters",
                               lineno, m.start(kind) + 1)
                append(token((NUMBER, word, lineno, m.start(kind) + 1)))
            elif kind == "op":
                append(token((OP, m.group(kind), lineno, m.start(kind) + 1)))
            elif kind == "name":
                word = m.group(kind)
                append(token((KEYWORD if word in KEYWORDS else NAME, word, lineno, m.start(kind) + 1)))
            elif kind == "open":
                depth += 1
                if depth > MAX_NESTING:
                    raise fail(too_deep, lineno, m.start(kind) + 1)
                word = m.group(kind)
                prev = tokens[-1] if tokens else None
                lists.append(word == "[" and not (prev is not None and (
                    prev.kind in (NUMBER, NAME, Tok.STRING) or (prev.kind is OP and prev.text in ")]")
                    or (prev.kind is KEYWORD and prev.text in ("True", "False")))))  # else an index
                append(token((OP, word, lineno, m.start(kind) + 1)))
            elif kind == "close":
                depth = max(0, depth - 1)
                if len(lists) > 1:
                    lists.pop()
                append(token((OP, m.group(kind), lineno, m.start(kind) + 1)))
            elif kind == "pose":
                depth += 1
                if depth > MAX_NESTING:
                    raise fail(too_deep, lineno, m.start(kind) + 1)
                lists.append(False)
                append(token((Tok.POSE_OPEN, "p[", lineno, m.start(kind) + 1)))
            elif kind == "string":
                append(token((Tok.STRING, _ESCAPE.sub(r"\1", m.group(kind)[1:-1]), lineno, m.start(kind) + 1)))
            elif kind == "malformed":
                start = m.start("number")
                raise fail(f"malformed number {quoted(text[start:m.end()], 40)}", lineno, start + 1)
            elif kind == "unterminated":
                raise fail("unterminated string", lineno, m.start(kind) + 1)
            elif kind == "bad":
                raise fail(f"unexpected character {m.group(kind)!r}", lineno, m.start(kind) + 1)
            else:  # a comment, or None: the blanks before the end of the line
                break
        if len(tokens) > MAX_TOKENS:  # islice stopped the line there
            raise fail(too_many(), tokens[-1].line, tokens[-1].col)
        if depth == 0 and tokens and tokens[-1].kind is not Tok.NEWLINE:
            append(Token(Tok.NEWLINE, "", lineno, len(text) + 1))
    tokens.append(Token(Tok.EOF, "", len(lines), len(lines[-1]) + 1))
    return tokens
