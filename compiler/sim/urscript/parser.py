"""Recursive-descent parser: URScript text -> `Program`, or URScriptSyntaxError at line:col.

Grammar (the subset cellocc needs, see docs/interpreter.md):
    program   := NEWLINE* funcdef NEWLINE* EOF
    funcdef   := 'def' NAME '(' [param (',' param)*] ')' ':' NEWLINE block 'end'
    param     := NAME ['=' expr]
    block     := (stmt NEWLINE)*
    stmt      := funcdef | if | while | 'return' [expr] | 'break' | 'continue' | 'halt'
               | ('global' | 'local') NAME '=' expr | target '=' expr | expr
    if        := 'if' expr ':' NEWLINE block ('elif' expr ':' NEWLINE block)* ['else' ':' NEWLINE block] 'end'
    while     := 'while' expr ':' NEWLINE block 'end'
    expr      := or ; or := and ('or' and)* ; and := not ('and' not)* ; not := 'not' not | cmp
    cmp       := sum [('==' | '!=' | '<' | '<=' | '>' | '>=') sum]
    sum       := prod (('+' | '-') prod)* ; prod := unary (('*' | '/' | '%') unary)*
    unary     := '-' unary | postfix ; postfix := atom ('[' expr ']')*
    atom      := NUMBER | STRING | 'True' | 'False' | NAME ['(' args ')'] | '[' items ']'
               | 'p[' items ']' | '(' expr ')'
"""
from __future__ import annotations

import gc
import re

import numpy as np

from compiler.sim.urscript import nodes as n
from compiler.sim.urscript.errors import URScriptSyntaxError
from compiler.sim.urscript.lexer import MAX_NESTING, MAX_TOKENS, Tok, Token, run_tokens, too_many, tokenize_lines

_COMPARISONS = frozenset(("==", "!=", "<", "<=", ">", ">="))
# Binding power of the binary operators, loosest first (the grammar's levels above);
# 'not' (a prefix) sits between 'and' and the comparisons.
_OR, _AND, _NOT, _CMP, _SUM, _PROD = range(1, 7)
_BINARY = {"or": _OR, "and": _AND, "==": _CMP, "!=": _CMP, "<": _CMP, "<=": _CMP, ">": _CMP, ">=": _CMP,
           "+": _SUM, "-": _SUM, "*": _PROD, "/": _PROD, "%": _PROD}
_DELIMITERS = frozenset((",", ")", "]"))
_REFUSED_CHAR = re.compile(r"[^\x00-\xff]|\r")
# Keywords of full URScript this interpreter does not run: refused at parse time, by name.
_UNSUPPORTED = {
    "thread": "threads ('thread') are not supported by this interpreter",
    "sec": "secondary programs ('sec') are not supported by this interpreter",
    "run": "threads ('run') are not supported by this interpreter",
    "join": "threads ('join') are not supported by this interpreter",
    "kill": "threads ('kill') are not supported by this interpreter",
}
_BLOCK_END = ("end", "elif", "else")
# An expression tree deeper than this is refused. Nesting is capped by MAX_NESTING, but a
# chain of left-associative operators (1+1+...+1) or indexes (x[0][0]...) grows the tree
# without nesting: its depth is what every walk of the tree (the interpreter's evaluation,
# a node's repr or ==) recurses on. Emitted scripts are 3 deep.
MAX_EXPR_DEPTH = 100


def parse_program(text: str, path: str = "<script>") -> n.Program:
    """Parse a whole script: one top-level `def name(): ... end`."""
    # The tokens and the tree hold no cycles: the collector's passes over millions of
    # young objects would only add a third to the time of a big script.
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return _Parser(text, path).program()
    finally:
        if was_enabled:
            gc.enable()


def check_socket_format(text: str, path: str = "<script>") -> None:
    """The layout a script sent to port 30002 needs (FACTS.md §1), else URScriptSyntaxError at the line.

    The first line is `def name():` in column 1, every other non-blank line
    is indented by at least one space, the last line is `end` in column 1,
    lines end with a bare newline and the text is extended ASCII (Latin-1).
    """
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()

    def fail(msg: str, i: int, col: int = 1) -> URScriptSyntaxError:
        return URScriptSyntaxError(msg, path=path, line=i + 1, col=col, source_line=lines[i] if i < len(lines) else "")

    if not lines:
        raise URScriptSyntaxError("empty script", path=path, line=1, col=1)
    refused = _REFUSED_CHAR.search(text)
    if refused is not None:
        i = text.count("\n", 0, refused.start())
        bad = refused.start() - (text.rfind("\n", 0, refused.start()) + 1)
        what = "a carriage return (lines must end with a bare newline)" if refused.group() == "\r" else \
            f"non-ASCII character {refused.group()!r}"
        raise fail(f"{what} is not accepted by the controller", i, bad + 1)
    if not (lines[0].startswith("def ") and lines[0].rstrip().endswith(":")):
        raise fail("the first line must be 'def name():' starting in column 1", 0)
    if lines[-1] != "end":
        raise fail("the last line must be 'end' in column 1", len(lines) - 1)
    for i in range(1, len(lines) - 1):
        if lines[i].strip() and not lines[i].startswith(" "):
            raise fail("every line between 'def' and the final 'end' must be indented by at least one space", i)


def _number(text: str) -> int | float:
    """A NUMBER token's value: a float if it has a point or an exponent (1e400 is inf: the
    functions that take it refuse it at run time)."""
    return float(text) if "." in text or "e" in text or "E" in text else int(text)


def _compact(values: list[int | float], floats: bool) -> np.ndarray | tuple[int | float, ...]:
    """A NumberList's values: one array if all are floats, or all ints that int64 holds (tolist() gives
    them back as they were read), else a tuple."""
    if floats:
        return np.array(values, dtype=np.float64)
    if all(type(v) is int for v in values) and -_INT64 <= min(values) and max(values) < _INT64:
        return np.array(values, dtype=np.int64)
    return tuple(values)


_INT64 = 2**63
# An item of a NUMBERS run with neither a point nor an exponent: an int literal.
_INT_ITEM = re.compile(r"(?:^|,)[ \t]*-?[0-9]+[ \t]*(?:,|$)")


class _Parser:
    def __init__(self, text: str, path: str):
        self.path = path
        self.text = text
        self.lines = tuple(text.split("\n"))
        self.toks = tokenize_lines(self.lines, path)
        self.i = 0
        self.loop_depth = 0  # 'break'/'continue' are only valid inside a while
        self.nesting = 0  # open brackets, blocks, '-' and 'not' around the current token
        self.depth = 0  # tree depth of the expression just parsed (a leaf is 1)
        self.body_depth = 0  # the deepest blocks + expression depth in the function being parsed

    # -- token helpers (the hot paths index self.toks directly) ----------------
    @property
    def tok(self) -> Token:
        return self.toks[self.i]

    def error(self, msg: str, tok: Token | None = None) -> URScriptSyntaxError:
        t = tok or self.tok
        return URScriptSyntaxError(msg, path=self.path, line=t.line, col=t.col,
                                   source_line=self.lines[t.line - 1] if t.line <= len(self.lines) else "")

    def describe(self, t: Token) -> str:
        if t.kind is Tok.NUMBERS:
            t = run_tokens(t)[0]
        return t.kind.value if t.kind in (Tok.NEWLINE, Tok.EOF) else repr(t.text)

    def at(self, kind: Tok, text: str | None = None) -> bool:
        t = self.toks[self.i]
        return t.kind is kind and (text is None or t.text == text)

    def at_op(self, text: str) -> bool:
        t = self.toks[self.i]
        return t.kind is Tok.OP and t.text == text

    def at_kw(self, text: str) -> bool:
        t = self.toks[self.i]
        return t.kind is Tok.KEYWORD and t.text == text

    def advance(self) -> Token:
        t = self.toks[self.i]
        self.i += 1
        return t

    def expect(self, kind: Tok, text: str | None = None, what: str = "") -> Token:
        t = self.toks[self.i]
        if t.kind is not kind or (text is not None and t.text != text):
            wanted = what or (repr(text) if text else kind.value)
            raise self.error(f"expected {wanted}, found {self.describe(t)}")
        self.i += 1
        return t

    def skip_newlines(self) -> None:
        while self.toks[self.i].kind is Tok.NEWLINE:
            self.i += 1

    def too_deep(self, t: Token) -> URScriptSyntaxError:
        return self.error(f"the expression is more than {MAX_EXPR_DEPTH} operations deep (a chain of "
                          "operators or indexes); split it over several statements", t)

    def enter(self, t: Token) -> None:
        """One level deeper; the caller steps back out with `self.nesting -= 1`."""
        self.nesting += 1
        if self.nesting > MAX_NESTING:
            raise self.error(f"nested more than {MAX_NESTING} deep (brackets, blocks, '-' or 'not'); "
                             "split the expression or the block", t)

    # -- program and statements ----------------------------------------------
    def program(self) -> n.Program:
        self.skip_newlines()
        self.check_supported()
        if not self.at_kw("def"):
            raise self.error(f"expected 'def' (a script is one 'def name(): ... end'), found {self.describe(self.tok)}")
        main = self.funcdef()
        self.skip_newlines()
        if not self.at(Tok.EOF):
            raise self.error(f"expected end of file after the program's 'end', found {self.describe(self.tok)}")
        return n.Program.of_lines(self.path, main, self.text, self.lines)

    def check_supported(self) -> None:
        if self.tok.kind is Tok.KEYWORD and self.tok.text in _UNSUPPORTED:
            raise self.error(_UNSUPPORTED[self.tok.text])

    def funcdef(self) -> n.FuncDef:
        start = self.expect(Tok.KEYWORD, "def")
        name = self.expect(Tok.NAME, what="a function name").text
        self.expect(Tok.OP, "(")
        outer_depth, self.body_depth = self.body_depth, 0  # its defaults are evaluated in its call
        params: list[n.Param] = []
        if not self.at_op(")"):
            while True:
                pname = self.expect(Tok.NAME, what="a parameter name")
                if any(p.name == pname.text for p in params):
                    raise self.error(f"duplicate parameter {pname.text!r}", pname)
                default = None
                if self.at_op("="):
                    self.advance()
                    default = self.expr()
                elif params and params[-1].default is not None:
                    raise self.error(f"parameter {pname.text!r} without a default follows one with a default", pname)
                params.append(n.Param(pname.text, default))
                if not self.at_op(","):
                    break
                self.advance()
        self.expect(Tok.OP, ")")
        self.expect(Tok.OP, ":")
        self.expect(Tok.NEWLINE)
        outer_loops, self.loop_depth = self.loop_depth, 0
        body = self.block(start, "def")
        self.loop_depth = outer_loops
        self.expect_end(start, "def")
        depth, self.body_depth = self.body_depth, outer_depth
        return n.FuncDef(name, tuple(params), body, start.line, start.col, depth)

    def expect_end(self, opener: Token, what: str) -> None:
        if not self.at_kw("end"):
            raise self.error(f"expected 'end' closing the '{what}' on line {opener.line}, found {self.describe(self.tok)}")
        self.advance()

    def block(self, opener: Token, what: str) -> tuple[n.Stmt, ...]:
        self.enter(opener)
        toks = self.toks
        body: list[n.Stmt] = []
        while True:
            t = toks[self.i]
            while t.kind is Tok.NEWLINE:
                self.i += 1
                t = toks[self.i]
            if t.kind is Tok.EOF:
                raise self.error(f"expected 'end' closing the '{what}' on line {opener.line}, found end of file")
            if t.kind is Tok.KEYWORD and t.text in _BLOCK_END:
                self.nesting -= 1
                return tuple(body)
            body.append(self.statement())
            if toks[self.i].kind is not Tok.NEWLINE:
                raise self.error(f"expected end of line after the statement, found {self.describe(self.tok)}")

    def statement(self) -> n.Stmt:
        t = self.toks[self.i]
        if t.kind is Tok.KEYWORD:
            self.check_supported()
            if t.text == "def":
                return self.funcdef()
            if t.text == "if":
                return self.if_stmt()
            if t.text == "while":
                self.advance()
                cond = self.expr()
                self.expect(Tok.OP, ":")
                self.expect(Tok.NEWLINE)
                self.loop_depth += 1
                body = self.block(t, "while")
                self.loop_depth -= 1
                self.expect_end(t, "while")
                return n.While(cond, body, t.line, t.col)
            if t.text == "return":
                self.advance()
                value = None if self.at(Tok.NEWLINE) else self.expr()
                return n.Return(value, t.line, t.col)
            if t.text in ("break", "continue", "halt"):
                if t.text != "halt" and self.loop_depth == 0:
                    raise self.error(f"'{t.text}' outside a while loop")
                self.advance()
                return {"break": n.Break, "continue": n.Continue, "halt": n.Halt}[t.text](t.line, t.col)
            if t.text in ("global", "local"):
                self.advance()
                name = self.expect(Tok.NAME, what="a variable name")
                self.expect(Tok.OP, "=")
                return n.Assign(n.Name(name.text, name.line, name.col), self.expr(), t.text, t.line, t.col)
        expr = self.expr()
        if self.at_op("="):
            if not isinstance(expr, (n.Name, n.Index)):
                raise self.error("cannot assign to this expression (only to a name or an indexed name)", t)
            self.advance()
            return n.Assign(expr, self.expr(), "", t.line, t.col)
        return n.ExprStmt(expr, t.line, t.col)

    def if_stmt(self) -> n.If:
        start = self.advance()
        branches = []
        opener = start
        while True:
            cond = self.expr()
            self.expect(Tok.OP, ":")
            self.expect(Tok.NEWLINE)
            branches.append((cond, self.block(opener, "if")))
            if self.at_kw("elif"):
                opener = self.advance()
                continue
            break
        orelse: tuple[n.Stmt, ...] = ()
        if self.at_kw("else"):
            opener = self.advance()
            self.expect(Tok.OP, ":")
            self.expect(Tok.NEWLINE)
            orelse = self.block(opener, "if")
        self.expect_end(start, "if")
        return n.If(tuple(branches), orelse, start.line, start.col)

    # -- expressions ----------------------------------------------------------
    def expr(self, min_prec: int = _OR) -> n.Expr:
        """The operators binding at least as tightly as `min_prec`, left-associative
        (precedence climbing: the grammar's or/and/not/cmp/sum/prod levels in one loop)."""
        toks = self.toks
        t = toks[self.i]
        self.enter(t)
        if t.kind is Tok.KEYWORD and t.text == "not" and min_prec <= _NOT:
            self.i += 1
            left = n.Unary("not", self.expr(_NOT), t.line, t.col)
            depth = self.depth + 1
        else:
            left = self.unary()
            depth = self.depth
        while True:
            op = toks[self.i]
            prec = _BINARY.get(op.text) if op.kind is Tok.OP or op.kind is Tok.KEYWORD else None
            if prec is None or prec < min_prec:
                if depth > MAX_EXPR_DEPTH:  # a '-', 'not', call or list around a deep operand
                    raise self.too_deep(t)
                self.nesting -= 1
                self.depth = depth
                if depth + self.nesting > self.body_depth:
                    self.body_depth = depth + self.nesting
                return left
            self.i += 1
            right = self.expr(prec + 1)
            depth = (depth if depth > self.depth else self.depth) + 1
            if depth > MAX_EXPR_DEPTH:
                raise self.too_deep(op)
            left = n.Binary(op.text, left, right, op.line, op.col)
            if prec == _CMP:
                t = toks[self.i]
                if t.kind is Tok.OP and t.text in _COMPARISONS:
                    raise self.error("comparisons cannot be chained; use 'and'")

    def operand(self) -> n.Expr:
        """An argument or list item: expr(), with a shortcut for the commonest one, a (negative)
        number literal before ',', ')' or ']' (what expr() would return, without its calls)."""
        toks, i = self.toks, self.i
        t = toks[i]
        if t.kind is Tok.NUMBERS:  # a run in a list that is not all numbers: its tokens one by one
            split = run_tokens(t)
            if len(toks) + len(split) - 1 > MAX_TOKENS:
                raise self.error(too_many(), t)
            toks[i:i + 1] = split
            t = toks[i]
        if t.kind is Tok.NUMBER:
            nxt = toks[i + 1]
            if nxt.kind is Tok.OP and nxt.text in _DELIMITERS:
                self.i = i + 1
                self.depth = 1
                return n.Number(_number(t.text), t.line, t.col)
        elif t.kind is Tok.OP and t.text == "-" and toks[i + 1].kind is Tok.NUMBER:
            nxt = toks[i + 2]
            if nxt.kind is Tok.OP and nxt.text in _DELIMITERS:
                self.i = i + 2
                self.depth = 1
                return n.Number(-_number(toks[i + 1].text), t.line, t.col)
        return self.expr()

    def unary(self) -> n.Expr:
        t = self.toks[self.i]
        if t.kind is Tok.OP and t.text == "-":
            self.i += 1
            self.enter(t)
            operand = self.unary()
            self.nesting -= 1
            if isinstance(operand, n.Number):  # fold "-1" into a literal
                return n.Number(-operand.value, t.line, t.col)
            self.depth += 1
            return n.Unary("-", operand, t.line, t.col)
        e = self.atom()
        while self.at_op("["):
            target_depth = self.depth
            op = self.advance()
            idx = self.expr()
            self.expect(Tok.OP, "]")
            self.depth = (target_depth if target_depth > self.depth else self.depth) + 1
            if self.depth > MAX_EXPR_DEPTH:
                raise self.too_deep(op)
            e = n.Index(e, idx, op.line, op.col)
        return e

    def atom(self) -> n.Expr:
        t = self.toks[self.i]
        kind = t.kind
        if kind is Tok.NUMBER:
            self.i += 1
            self.depth = 1
            return n.Number(_number(t.text), t.line, t.col)
        if kind is Tok.NAME:
            self.i += 1
            if self.at_op("("):
                return self.call(t)
            self.depth = 1
            return n.Name(t.text, t.line, t.col)
        if kind is Tok.STRING:
            self.i += 1
            self.depth = 1
            return n.String(t.text, t.line, t.col)
        if kind is Tok.KEYWORD and t.text in ("True", "False"):
            self.i += 1
            self.depth = 1
            return n.Bool(t.text == "True", t.line, t.col)
        if kind is Tok.POSE_OPEN:
            self.i += 1
            items = self.items("]")
            if len(items) != 6:
                raise self.error(f"a pose p[...] has 6 elements, this one has {len(items)}", t)
            return n.PoseExpr(items, t.line, t.col)
        if kind is Tok.OP and t.text == "[":
            self.i += 1
            return self.number_list(t) or n.ListExpr(self.items("]"), t.line, t.col)
        if kind is Tok.OP and t.text == "(":
            self.i += 1
            e = self.expr()
            self.expect(Tok.OP, ")")
            return e
        raise self.error(f"expected an expression, found {self.describe(t)}")

    def number_list(self, opener: Token) -> n.NumberList | None:
        """After '[': a list of number literals with at least one NUMBERS run, as items() would read
        it (each item a number, or '-' and a number, before ',' or ']'), or None (nothing consumed)."""
        toks, i = self.toks, self.i
        values: list[int | float] = []
        runs = False
        floats = True  # every value so far a float (the data's)
        while True:
            t = toks[i]
            if t.kind is Tok.NUMBERS:
                runs = True
                pieces = t.text.split(",")
                # all floats (the data's: a point in each; a number has one at most): float() reads them as _number
                if t.text.count(".") == len(pieces) or _INT_ITEM.search(t.text) is None:
                    values.extend(map(float, pieces))
                else:
                    floats = False
                    values.extend(-_number(x[1:].strip()) if x[0] == "-" else _number(x)
                                  for x in (x.strip() for x in pieces))
                i += 1
            elif t.kind is Tok.NUMBER and toks[i + 1].kind is Tok.OP and toks[i + 1].text in ",]":
                values.append(_number(t.text))
                floats = floats and type(values[-1]) is float
                i += 1
            elif (t.kind is Tok.OP and t.text == "-" and toks[i + 1].kind is Tok.NUMBER
                  and toks[i + 2].kind is Tok.OP and toks[i + 2].text in ",]"):
                values.append(-_number(toks[i + 1].text))
                floats = floats and type(values[-1]) is float
                i += 2
            else:
                return None
            t = toks[i]
            if t.kind is not Tok.OP or t.text not in ",]":
                return None
            i += 1
            if t.text == "]":
                break
            if toks[i].kind is Tok.OP and toks[i].text == "]":  # a trailing comma: items() wants an item
                return None
        if not runs:
            return None
        self.i = i
        self.depth = 2  # as items() of number literals leaves it
        return n.NumberList(_compact(values, floats), opener.line, opener.col)

    def items(self, close: str) -> tuple[n.Expr, ...]:
        out: list[n.Expr] = []
        depth = 0
        if not self.at_op(close):
            while True:
                out.append(self.operand())
                if self.depth > depth:
                    depth = self.depth
                if not self.at_op(","):
                    break
                self.i += 1
        self.expect(Tok.OP, close)
        self.depth = depth + 1
        return tuple(out)

    def call(self, name: Token) -> n.Call:
        self.expect(Tok.OP, "(")
        toks = self.toks
        args: list[n.Expr] = []
        kwargs: list[tuple[str, n.Expr]] = []
        depth = 0
        if not self.at_op(")"):
            while True:
                t = toks[self.i]
                nxt = toks[self.i + 1] if self.i + 1 < len(toks) else t  # t is EOF: the operand says so
                if t.kind is Tok.NAME and nxt.kind is Tok.OP and nxt.text == "=":
                    self.i += 2
                    if any(k == t.text for k, _ in kwargs):
                        raise self.error(f"keyword argument {t.text!r} given twice", t)
                    kwargs.append((t.text, self.operand()))
                else:
                    if kwargs:
                        raise self.error("positional argument after a keyword argument", t)
                    args.append(self.operand())
                if self.depth > depth:
                    depth = self.depth
                if not self.at_op(","):
                    break
                self.i += 1
        self.expect(Tok.OP, ")")
        self.depth = depth + 1
        return n.Call(name.text, tuple(args), tuple(kwargs), name.line, name.col)
