"""Tokens of URScript, each with its 1-based line and column.

Newlines end statements, except inside brackets (a call or list may span
lines). `#` starts a comment; PolyScope's `$ n "label"` lines are comments
too. `p[` directly followed (no space) is the start of a pose literal.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

from compiler.sim.urscript.errors import URScriptSyntaxError

KEYWORDS = frozenset(
    {"def", "end", "if", "elif", "else", "while", "return", "global", "local", "and", "or", "not",
     "True", "False", "break", "continue", "halt", "thread", "sec", "run", "join", "kill"}
)
# Longest first, so "<=" wins over "<".
OPERATORS = ("==", "!=", "<=", ">=", "+", "-", "*", "/", "%", "<", ">", "=", "(", ")", "[", "]", ",", ":")


class Tok(enum.Enum):
    NUMBER = "number"
    STRING = "string"
    NAME = "name"
    KEYWORD = "keyword"
    OP = "operator"
    POSE_OPEN = "'p['"
    NEWLINE = "end of line"
    EOF = "end of file"


@dataclass(frozen=True, slots=True)
class Token:
    kind: Tok
    text: str
    line: int
    col: int


def tokenize(source: str, path: str) -> list[Token]:
    """Split `source` into tokens; raises URScriptSyntaxError on a bad character or string."""
    lines = source.split("\n")
    tokens: list[Token] = []
    depth = 0  # bracket nesting: newlines inside brackets are not statement ends

    def fail(msg: str, line: int, col: int) -> URScriptSyntaxError:
        return URScriptSyntaxError(msg, path=path, line=line, col=col, source_line=lines[line - 1])

    for lineno, raw in enumerate(lines, start=1):
        text = raw.rstrip("\r")
        if text.lstrip().startswith("$"):
            continue
        i, n = 0, len(text)
        while i < n:
            c = text[i]
            col = i + 1
            if c in " \t":
                i += 1
            elif c == "#":
                break
            elif c.isdigit() or (c == "." and i + 1 < n and text[i + 1].isdigit()):
                j = i
                while j < n and text[j].isdigit():
                    j += 1
                if j < n and text[j] == ".":
                    j += 1
                    while j < n and text[j].isdigit():
                        j += 1
                if j < n and text[j] in "eE":
                    k = j + 1
                    if k < n and text[k] in "+-":
                        k += 1
                    if k < n and text[k].isdigit():
                        j = k
                        while j < n and text[j].isdigit():
                            j += 1
                    else:
                        raise fail(f"malformed number {text[i:k]!r}", lineno, col)
                if j < n and (text[j].isalpha() or text[j] == "_"):
                    raise fail(f"malformed number {text[i:j + 1]!r}", lineno, col)
                tokens.append(Token(Tok.NUMBER, text[i:j], lineno, col))
                i = j
            elif c.isalpha() or c == "_":
                j = i
                while j < n and (text[j].isalnum() or text[j] == "_"):
                    j += 1
                word = text[i:j]
                if word == "p" and j < n and text[j] == "[":
                    tokens.append(Token(Tok.POSE_OPEN, "p[", lineno, col))
                    depth += 1
                    j += 1
                else:
                    tokens.append(Token(Tok.KEYWORD if word in KEYWORDS else Tok.NAME, word, lineno, col))
                i = j
            elif c == '"':
                j = i + 1
                chars = []
                while j < n and text[j] != '"':
                    if text[j] == "\\" and j + 1 < n:
                        j += 1
                    chars.append(text[j])
                    j += 1
                if j >= n:
                    raise fail("unterminated string", lineno, col)
                tokens.append(Token(Tok.STRING, "".join(chars), lineno, col))
                i = j + 1
            else:
                op = next((o for o in OPERATORS if text.startswith(o, i)), None)
                if op is None:
                    raise fail(f"unexpected character {c!r}", lineno, col)
                if op in "([":
                    depth += 1
                elif op in ")]":
                    depth = max(0, depth - 1)
                tokens.append(Token(Tok.OP, op, lineno, col))
                i += len(op)
        if depth == 0 and tokens and tokens[-1].kind is not Tok.NEWLINE:
            tokens.append(Token(Tok.NEWLINE, "", lineno, len(text) + 1))
    last = len(lines)
    tokens.append(Token(Tok.EOF, "", last, len(lines[-1]) + 1))
    return tokens
