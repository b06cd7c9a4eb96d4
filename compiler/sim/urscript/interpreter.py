"""Evaluation of a parsed URScript program, as a generator of `Wait`s.

`Interpreter.run()` executes the program's statements and yields each time a
built-in blocks (a move, sleep, sync); the controller resumes it when the
wait is over. Statements in between take no time. More than
`max_statements_per_tick` statements without a wait is the controller's
"infinite loop detected" runtime error.

Scopes: the variables of the program's main `def` are the globals. In a
nested function a plain assignment makes a local (unless the name already is
a local), `global x = e` assigns the global; names are looked up in the
locals, then the globals. Functions defined anywhere in a body are known
from the start of that body (the controller compiles the whole program first).
"""
from __future__ import annotations

import sys
from collections.abc import Callable, Generator, Mapping
from typing import NoReturn

from compiler.errors import CelloccError
from compiler.sim.urscript import nodes as n
from compiler.sim.urscript.errors import JointLimitError, URScriptError, URScriptRuntimeError
from compiler.sim.urscript.functions import Builtin, Wait
from compiler.sim.urscript.values import BuiltinError, Pose, Value, is_number, to_str, type_name

Gen = Generator[Wait, None, Value]
_NUMBER_TYPES = frozenset((int, float))
# Nested user-function calls allowed before the program is stopped (each costs several Python frames).
MAX_CALL_DEPTH = 100
# A call is refused unless its body fits on Python's stack: evaluating it stacks at most 2 frames
# a level of its FuncDef.depth (blocks and expression tree, which the parser bounds), and this
# many for the call itself and the built-ins it runs.
_CALL_FRAMES = 60


def _stack_deeper_than(frames: int) -> bool:
    """Whether more than `frames` Python frames are on the stack (sys._getframe walks them in C)."""
    try:
        sys._getframe(frames)
    except ValueError:
        return False
    return True


class _Return(Exception):
    def __init__(self, value: Value):
        self.value = value


class _Break(Exception):
    pass


class _Continue(Exception):
    pass


class _Halt(Exception):
    pass


class Interpreter:
    """Runs `program` with the built-ins `functions`; `now_s()` gives the controller clock for errors."""

    def __init__(
        self,
        program: n.Program,
        functions: Mapping[str, Builtin],
        now_s: Callable[[], float],
        max_statements_per_tick: int,
        natives: Mapping[str, Callable[..., Generator[Wait, None, Value] | None]] | None = None,
    ):
        self.program = program
        self.functions = functions
        # name -> native run of a user function: (interpreter, def, call, args, kwargs) -> its Waits, or
        # None where the function must be interpreted (spline_native.py says when it may stand in)
        self.natives = dict(natives or {})
        self.now_s = now_s
        self.max_statements_per_tick = max_statements_per_tick
        self.globals: dict[str, Value] = {}
        self.user_functions: dict[str, n.FuncDef] = {}
        self.statements_this_tick = 0
        self.call_depth = 0
        self.line = program.main.line  # line of the statement being executed
        self._pure: dict[int, bool] = {}  # id(expression node) -> it cannot block (the tree lives as long)

    def fail(self, node: object, message: str) -> NoReturn:
        line, col = getattr(node, "line", self.line), getattr(node, "col", 1)
        raise URScriptRuntimeError(message, path=self.program.path, line=line, col=col,
                                   source_line=self.program.source_line(line), time_s=self.now_s())

    def run(self) -> Generator[Wait, None, None]:
        """Execute the main function; returns at its end, `halt` or a top-level `return`."""
        self.hoist(self.program.main.body)
        try:
            yield from self.block(self.program.main.body, None)
        except (_Halt, _Return):
            return

    def hoist(self, body: tuple[n.Stmt, ...]) -> None:
        for s in body:
            if isinstance(s, n.FuncDef):
                if s.name in self.functions:
                    self.fail(s, f"function {s.name!r} redefines a built-in function")
                self.user_functions[s.name] = s

    # -- statements -------------------------------------------------------------
    def block(self, body: tuple[n.Stmt, ...], local: dict[str, Value] | None) -> Generator[Wait, None, None]:
        for s in body:
            self.line = s.line
            self.statements_this_tick += 1
            if self.statements_this_tick > self.max_statements_per_tick:
                self.fail(s, f"infinite loop detected: more than {self.max_statements_per_tick} statements "
                             "in one control period without a move, sleep or sync")
            if isinstance(s, n.ExprStmt):
                yield from self.eval(s.expr, local)
            elif isinstance(s, n.Assign):
                yield from self.assign(s, local)
            elif isinstance(s, n.If):
                for cond, branch in s.branches:
                    if self.truth((yield from self.eval(cond, local)), cond, "if"):
                        yield from self.block(branch, local)
                        break
                else:
                    yield from self.block(s.orelse, local)
            elif isinstance(s, n.While):
                while self.truth((yield from self.eval(s.cond, local)), s.cond, "while"):
                    try:
                        yield from self.block(s.body, local)
                    except _Break:
                        break
                    except _Continue:
                        pass
                    # Each loop check counts, so an empty-bodied busy loop is caught too.
                    self.statements_this_tick += 1
                    if self.statements_this_tick > self.max_statements_per_tick:
                        self.fail(s, f"infinite loop detected: more than {self.max_statements_per_tick} statements "
                                     "in one control period without a move, sleep or sync")
            elif isinstance(s, n.Return):
                value = None if s.value is None else (yield from self.eval(s.value, local))
                raise _Return(value)
            elif isinstance(s, n.Break):
                raise _Break()
            elif isinstance(s, n.Continue):
                raise _Continue()
            elif isinstance(s, n.Halt):
                raise _Halt()
            elif isinstance(s, n.FuncDef):
                pass  # hoisted when its enclosing body started
            else:
                self.fail(s, f"unsupported statement {type(s).__name__}")

    def assign(self, s: n.Assign, local: dict[str, Value] | None) -> Generator[Wait, None, None]:
        value = yield from self.eval(s.value, local)
        if isinstance(value, list):
            value = list(value)  # URScript assigns arrays by value
        target = s.target
        if isinstance(target, n.Name):
            scope = self.scope_for(target.id, s.scope, local)
            scope[target.id] = value
            return
        # x[i] = v (also on a pose, which gets a new value)
        if not isinstance(target.target, n.Name):
            self.fail(target, "only a variable's elements can be assigned (x[i] = ...)")
        name = target.target.id
        container = self.lookup(target.target, local)
        idx = yield from self.eval(target.index, local)
        i = self.index_of(container, idx, target)
        if isinstance(container, Pose):
            if not is_number(value):
                self.fail(target, f"a pose element must be a number, got {type_name(value)}")
            vals = list(container.values)
            vals[i] = float(value)
            self.scope_for(name, s.scope, local)[name] = Pose(tuple(vals))
        else:
            container[i] = value

    def scope_for(self, name: str, declared: str, local: dict[str, Value] | None) -> dict[str, Value]:
        if local is None or declared == "global":
            return self.globals
        return local

    def truth(self, value: Value, node: object, what: str) -> bool:
        if not isinstance(value, bool):
            self.fail(node, f"the {what} condition must be a bool, got {type_name(value)} {to_str(value)}")
        return value

    # -- expressions ------------------------------------------------------------
    def lookup(self, e: n.Name, local: dict[str, Value] | None) -> Value:
        if local is not None and e.id in local:
            return local[e.id]
        if e.id in self.globals:
            return self.globals[e.id]
        self.fail(e, f"variable {e.id!r} is not defined")

    def pure(self, e: n.Expr) -> bool:
        """True if evaluating e cannot block: it calls no user function and no blocking built-in.
        Such an expression is evaluated by `value`, without a generator a node (most of the time of
        a speedj loop, where every tick evaluates dozens of nodes)."""
        key = id(e)
        known = self._pure.get(key)
        if known is None:
            if isinstance(e, n.Call):
                b = self.functions.get(e.func)
                known = (b is not None and not b.blocking and all(self.pure(a) for a in e.args)
                         and all(self.pure(a) for _, a in e.kwargs))
            elif isinstance(e, (n.ListExpr, n.PoseExpr)):
                known = all(self.pure(i) for i in e.items)
            elif isinstance(e, n.Index):
                known = self.pure(e.target) and self.pure(e.index)
            elif isinstance(e, n.Unary):
                known = self.pure(e.operand)
            elif isinstance(e, n.Binary):
                known = self.pure(e.left) and self.pure(e.right)
            else:
                known = True
            self._pure[key] = known
        return known

    def value(self, e: n.Expr, local: dict[str, Value] | None) -> Value:
        """The value of a pure expression (see `pure`): the same rules as `eval`, by plain recursion."""
        t = type(e)
        if t is n.Binary:
            left = self.value(e.left, local)
            if e.op in ("and", "or"):
                lb = self.truth(left, e.left, f"'{e.op}'")
                if (e.op == "and" and not lb) or (e.op == "or" and lb):
                    return lb
                return self.truth(self.value(e.right, local), e.right, f"'{e.op}'")
            return self.binary_op(e, left, self.value(e.right, local))
        if t is n.Name:
            return self.lookup(e, local)
        if t is n.Number or t is n.Bool or t is n.String:
            return e.value
        if t is n.Index:
            return self.index_value(e, self.value(e.target, local), self.value(e.index, local))
        if t is n.Call:
            args = [self.value(a, local) for a in e.args]
            kwargs = {k: self.value(a, local) for k, a in e.kwargs}
            result = self.invoke(e, self.functions[e.func], args, kwargs)
            if isinstance(result, Wait):  # a built-in not marked blocking blocked: a bug here
                self.fail(e, f"internal error: {e.func}() blocked but is not marked as blocking")
            return result
        if t is n.ListExpr:
            return [self.value(i, local) for i in e.items]
        if t is n.NumberList:
            return e.items()
        if t is n.Unary:
            return self.unary_op(e, self.value(e.operand, local))
        if t is n.PoseExpr:
            return self.pose_value(e, [self.value(i, local) for i in e.items])
        self.fail(e, f"unsupported expression {type(e).__name__}")

    def eval(self, e: n.Expr, local: dict[str, Value] | None) -> Gen:
        if self.pure(e):
            return self.value(e, local)
        if isinstance(e, n.Call):
            return (yield from self.call(e, local))
        if isinstance(e, n.PoseExpr):
            vals = []
            for item in e.items:
                vals.append((yield from self.eval(item, local)))
            return self.pose_value(e, vals)
        if isinstance(e, n.ListExpr):
            out = []
            for item in e.items:
                out.append((yield from self.eval(item, local)))
            return out
        if isinstance(e, n.Index):
            container = yield from self.eval(e.target, local)
            idx = yield from self.eval(e.index, local)
            return self.index_value(e, container, idx)
        if isinstance(e, n.Unary):
            return self.unary_op(e, (yield from self.eval(e.operand, local)))
        if isinstance(e, n.Binary):
            return (yield from self.binary(e, local))
        self.fail(e, f"unsupported expression {type(e).__name__}")

    def pose_value(self, e: n.PoseExpr, vals: list[Value]) -> Pose:
        for item, v in zip(e.items, vals):
            if not is_number(v):
                self.fail(item, f"a pose element must be a number, got {type_name(v)} {to_str(v)}")
        return Pose(tuple(float(v) for v in vals))

    def index_value(self, e: n.Index, container: Value, idx: Value) -> Value:
        i = self.index_of(container, idx, e)
        return container.values[i] if isinstance(container, Pose) else container[i]

    def unary_op(self, e: n.Unary, v: Value) -> Value:
        if e.op == "not":
            return not self.truth(v, e, "'not'")
        if isinstance(v, list):
            return [-x for x in self.numbers(v, e, "unary '-'")]
        if not is_number(v):
            self.fail(e, f"unary '-' needs a number, got {type_name(v)}")
        return -v

    def index_of(self, container: Value, idx: Value, node: object) -> int:
        if not isinstance(container, (list, Pose)):
            self.fail(node, f"cannot index a {type_name(container)}")
        if not isinstance(idx, int) or isinstance(idx, bool):
            self.fail(node, f"an index must be an int, got {type_name(idx)} {to_str(idx)}")
        size = 6 if isinstance(container, Pose) else len(container)
        if not 0 <= idx < size:
            self.fail(node, f"index {idx} out of range for a {type_name(container)} of length {size}")
        return idx

    def binary(self, e: n.Binary, local: dict[str, Value] | None) -> Gen:
        left = yield from self.eval(e.left, local)
        if e.op in ("and", "or"):
            lb = self.truth(left, e.left, f"'{e.op}'")
            if (e.op == "and" and not lb) or (e.op == "or" and lb):
                return lb
            return self.truth((yield from self.eval(e.right, local)), e.right, f"'{e.op}'")
        return self.binary_op(e, left, (yield from self.eval(e.right, local)))

    def binary_op(self, e: n.Binary, left: Value, right: Value) -> Value:
        """Every binary operator but the short-circuit `and`/`or`, on evaluated operands."""
        op = e.op
        if type(left) is float and type(right) is float or type(left) is int and type(right) is int:
            pass  # the common case, numbers: skip the type checks below
        elif op in ("==", "!="):
            same = (is_number(left) and is_number(right)) or type(left) is type(right)
            if not same:
                self.fail(e, f"cannot compare {type_name(left)} with {type_name(right)}")
        elif isinstance(left, list) or isinstance(right, list):
            return self.list_arith(e, left, right)
        elif not (is_number(left) and is_number(right)):
            self.fail(e, f"operator '{op}' needs numbers, got {type_name(left)} and {type_name(right)}")
        if op == "+":
            return left + right
        if op == "-":
            return left - right
        if op == "*":
            return left * right
        if op == "==":
            return left == right
        if op == "!=":
            return left != right
        if op in ("/", "%"):
            if right == 0:
                self.fail(e, "division by zero")
            if op == "/":
                return left / right  # always a float, also for two ints
            return left % right
        return {"<": left < right, "<=": left <= right, ">": left > right, ">=": left >= right}[op]

    def numbers(self, v: list, node: object, what: str) -> list:
        if not set(map(type, v)) <= _NUMBER_TYPES:  # bool is not a number here
            self.fail(node, f"{what} on a list needs numbers in it, got {to_str(v)[:80]}")
        return v

    def list_arith(self, e: n.Binary, left: Value, right: Value) -> list:
        """Element-wise list arithmetic (what URCL's spline code uses): list + list and list - list of
        one length, number * list, list * number, list * list, list / number."""
        op = e.op
        if op not in ("+", "-", "*", "/"):
            self.fail(e, f"operator '{op}' cannot take a list ({type_name(left)} {op} {type_name(right)})")
        if isinstance(left, list) and isinstance(right, list):
            a, b = self.numbers(left, e.left, f"'{op}'"), self.numbers(right, e.right, f"'{op}'")
            if len(a) != len(b):
                self.fail(e, f"operator '{op}' on lists of lengths {len(a)} and {len(b)}")
            if op == "+":
                return [x + y for x, y in zip(a, b)]
            if op == "-":
                return [x - y for x, y in zip(a, b)]
            if op == "*":
                return [x * y for x, y in zip(a, b)]
            self.fail(e, "a list cannot be divided by a list")
        if op == "*" and is_number(left):
            return [left * x for x in self.numbers(right, e.right, "'*'")]
        if op in ("*", "/") and is_number(right):
            a = self.numbers(left, e.left, f"'{op}'")
            if op == "*":
                return [x * right for x in a]
            if right == 0:
                self.fail(e, "division by zero")
            return [x / right for x in a]
        self.fail(e, f"operator '{op}' needs two lists of one length, or a list and a number "
                     f"(got {type_name(left)} {op} {type_name(right)})")

    def call(self, e: n.Call, local: dict[str, Value] | None) -> Gen:
        args = []
        for a in e.args:
            args.append((yield from self.eval(a, local)))
        kwargs = {}
        for k, a in e.kwargs:
            kwargs[k] = yield from self.eval(a, local)
        fdef = self.user_functions.get(e.func)
        if fdef is not None:
            return (yield from self.call_user(fdef, e, args, kwargs))
        builtin = self.functions.get(e.func)
        if builtin is None:
            self.fail(e, f"unknown function {e.func!r}")
        result = self.invoke(e, builtin, args, kwargs)
        if isinstance(result, Wait):
            self.statements_this_tick = 0
            yield result
            self.statements_this_tick = 0
            if result.stop is not None:
                stop = result.stop
                raise JointLimitError(stop.message, kind=e.func, joint=stop.joint, value_rad=stop.value_rad,
                                      bound_rad=stop.bound_rad, path=self.program.path, line=e.line, col=e.col,
                                      source_line=self.program.source_line(e.line), time_s=self.now_s())
            return None
        return result

    def invoke(self, e: n.Call, builtin: Builtin, args: list[Value], kwargs: dict[str, Value]) -> Value | Wait:
        try:
            return builtin.fn(*builtin.bind(args, kwargs))
        except BuiltinError as exc:
            self.fail(e, str(exc))
        except URScriptError:
            raise
        except (CelloccError, ArithmeticError) as exc:
            self.fail(e, f"{e.func}(): {getattr(exc, 'message', None) or exc}")

    def call_user(self, fdef: n.FuncDef, e: n.Call, args: list[Value], kwargs: dict[str, Value]) -> Gen:
        native = self.natives.get(fdef.name)
        run = None if native is None else native(self, fdef, e, args, kwargs)
        if run is not None:
            try:
                return (yield from run)
            except BuiltinError as exc:
                self.fail(e, str(exc))
        names = [p.name for p in fdef.params]
        if len(args) > len(names):
            self.fail(e, f"{fdef.name}() takes at most {len(names)} arguments, got {len(args)}")
        frame: dict[str, Value] = dict(zip(names, args))
        for k, v in kwargs.items():
            if k not in names:
                self.fail(e, f"{fdef.name}() has no parameter {k!r}")
            if k in frame:
                self.fail(e, f"{fdef.name}() got parameter {k!r} twice")
            frame[k] = v
        if self.call_depth >= MAX_CALL_DEPTH:
            self.fail(e, f"call stack too deep: more than {MAX_CALL_DEPTH} nested function calls")
        if _stack_deeper_than(sys.getrecursionlimit() - 2 * fdef.depth - _CALL_FRAMES):
            self.fail(e, "call stack too deep: these nested calls and the expressions and blocks around them "
                         "nest deeper than the interpreter can follow; nest fewer calls")
        for p in fdef.params:
            if p.name not in frame:
                if p.default is None:
                    self.fail(e, f"{fdef.name}() is missing its argument {p.name!r}")
                frame[p.name] = yield from self.eval(p.default, None)
        self.hoist(fdef.body)
        caller_line = self.line
        self.call_depth += 1
        try:
            yield from self.block(fdef.body, frame)
        except _Return as r:
            return r.value
        finally:
            self.line = caller_line
            self.call_depth -= 1
        return None
