"""The URScript syntax tree: frozen dataclasses, each with its 1-based line and column."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Union

import numpy as np


@dataclass(frozen=True, slots=True)
class Number:
    value: int | float
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class Bool:
    value: bool
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class String:
    value: str
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class ListExpr:
    items: tuple[Expr, ...]
    line: int
    col: int


@dataclass(frozen=True, slots=True, eq=False)
class NumberList:
    """A list literal of number literals only, with lines of them (a compiled trajectory's data): its
    values, read in one go (the lexer's NUMBERS runs). All floats (the data's) or all ints within
    int64 are kept as one numpy array, 8 bytes a number (less than their text: a long trajectory's
    tree grows no faster than its script); a mix of the two as a tuple."""

    values: np.ndarray | tuple[int | float, ...]
    line: int
    col: int

    def items(self) -> list[int | float]:
        """The values as a URScript list (Python ints and floats, as the literals read)."""
        return self.values.tolist() if isinstance(self.values, np.ndarray) else list(self.values)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, NumberList):
            return NotImplemented
        return ((self.line, self.col) == (other.line, other.col) and len(self.values) == len(other.values)
                and self.items() == other.items() and list(map(type, self.items())) == list(map(type, other.items())))


@dataclass(frozen=True, slots=True)
class PoseExpr:
    """`p[x, y, z, rx, ry, rz]`: the parser checks there are six items."""

    items: tuple[Expr, ...]
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class Name:
    id: str
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class Index:
    target: Expr
    index: Expr
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class Unary:
    op: str  # "-" or "not"
    operand: Expr
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class Binary:
    op: str  # + - * / % == != < <= > >= and or
    left: Expr
    right: Expr
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class Call:
    func: str
    args: tuple[Expr, ...]
    kwargs: tuple[tuple[str, Expr], ...]
    line: int
    col: int


Expr = Union[Number, Bool, String, ListExpr, NumberList, PoseExpr, Name, Index, Unary, Binary, Call]


@dataclass(frozen=True, slots=True)
class Assign:
    """`x = e`, `x[i] = e`; scope is "global", "local" or "" (the default rule)."""

    target: Name | Index
    value: Expr
    scope: str
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class ExprStmt:
    expr: Expr
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class If:
    """`if c: ... elif c: ... else: ... end`: (condition, body) per branch, then the else body."""

    branches: tuple[tuple[Expr, tuple[Stmt, ...]], ...]
    orelse: tuple[Stmt, ...]
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class While:
    cond: Expr
    body: tuple[Stmt, ...]
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class Return:
    value: Expr | None
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class Break:
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class Continue:
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class Halt:
    line: int
    col: int


@dataclass(frozen=True, slots=True)
class Param:
    name: str
    default: Expr | None


@dataclass(frozen=True, slots=True)
class FuncDef:
    """depth: the deepest its body and defaults nest, blocks plus expression depth (what evaluating
    them stacks; the interpreter bounds the sum over nested calls)."""

    name: str
    params: tuple[Param, ...]
    body: tuple[Stmt, ...]
    line: int
    col: int
    depth: int


Stmt = Union[Assign, ExprStmt, If, While, Return, Break, Continue, Halt, FuncDef]


@dataclass(frozen=True, slots=True, eq=False)
class Program:
    """A parsed script: its one top-level `def` and the source, kept for error messages (the text
    itself and where each line starts: a long script is not held a second time as lines)."""

    path: str
    main: FuncDef
    source: str
    line_starts: np.ndarray  # (lines + 1,) offsets into source: line k (1-based) is [k-1, k) less its "\n"

    @classmethod
    def of_lines(cls, path: str, main: FuncDef, source: str, lines: tuple[str, ...]) -> Program:
        """With `lines`, source.split("\n")."""
        starts = np.zeros(len(lines) + 1, dtype=np.int64)
        np.cumsum(np.fromiter(map(len, lines), dtype=np.int64, count=len(lines)) + 1, out=starts[1:])
        return cls(path, main, source, starts)

    @property
    def n_lines(self) -> int:
        return len(self.line_starts) - 1

    def source_line(self, line: int) -> str:
        if not 0 < line <= self.n_lines:
            return ""
        return self.source[int(self.line_starts[line - 1]):int(self.line_starts[line]) - 1]
