"""The URScript syntax tree: frozen dataclasses, each with its 1-based line and column."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Union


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


@dataclass(frozen=True, slots=True)
class NumberList:
    """A list literal of number literals only, with lines of them (a compiled trajectory's data): its
    values, read in one go (the lexer's NUMBERS runs)."""

    values: tuple[int | float, ...]
    line: int
    col: int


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


@dataclass(frozen=True, slots=True)
class Program:
    """A parsed script: its one top-level `def` and the source, kept for error messages."""

    path: str
    main: FuncDef
    source_lines: tuple[str, ...]

    def source_line(self, line: int) -> str:
        return self.source_lines[line - 1] if 0 < line <= len(self.source_lines) else ""
