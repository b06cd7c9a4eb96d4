"""The lexer and parser: each construct's tree, and syntax errors at line:col."""
from pathlib import Path

import pytest

from compiler.errors import ScriptError
from compiler.sim.urscript import URScriptSyntaxError, check_socket_format, parse_program
from compiler.sim.urscript import nodes as n
from compiler.sim.urscript.lexer import MAX_NESTING, MAX_TOKENS, Tok, tokenize
from compiler.sim.urscript.parser import MAX_EXPR_DEPTH


def stmts(*lines: str) -> tuple:
    src = "def prog():\n" + "".join(f"  {line}\n" for line in lines) + "end\n"
    return parse_program(src, path="t.script").main.body


def expr(text: str) -> n.Expr:
    (s,) = stmts(f"x = {text}")
    return s.value


def syntax_error(src: str) -> URScriptSyntaxError:
    with pytest.raises(URScriptSyntaxError) as info:
        parse_program(src, path="piece.script")
    return info.value


def test_numbers_int_float_exponent():
    assert expr("42") == n.Number(42, 2, 7)
    assert isinstance(expr("42").value, int)
    assert expr("1.5").value == 1.5
    assert expr(".25").value == 0.25
    assert expr("1e-3").value == 1e-3
    assert expr("2.5E+2").value == 250.0
    assert isinstance(expr("1e3").value, float)
    assert expr("-3").value == -3  # folded


def test_literals_and_names():
    assert expr("True") == n.Bool(True, 2, 7)
    assert expr("False").value is False
    assert expr('"a b"') == n.String("a b", 2, 7)
    assert expr('"say \\"hi\\""').value == 'say "hi"'
    assert expr('"a # not a comment"').value == "a # not a comment"
    assert expr("speed") == n.Name("speed", 2, 7)


def test_list_pose_and_index():
    lst = expr("[1, 2.0, q[3]]")
    assert isinstance(lst, n.ListExpr) and len(lst.items) == 3
    assert isinstance(lst.items[2], n.Index)
    pose = expr("p[0.1, 0.2, 0.3, 0, 0, 3.14]")
    assert isinstance(pose, n.PoseExpr) and len(pose.items) == 6
    assert isinstance(expr("[]"), n.ListExpr)
    nested = expr("a[1][2]")
    assert isinstance(nested, n.Index) and isinstance(nested.target, n.Index)


def test_p_with_a_space_is_a_name_indexed():
    e = expr("p [0]")
    assert isinstance(e, n.Index) and e.target == n.Name("p", 2, 7)


def test_precedence():
    e = expr("1 + 2 * -x % 3")
    assert isinstance(e, n.Binary) and e.op == "+"
    assert e.right.op == "%" and e.right.left.op == "*"
    assert isinstance(e.right.left.right, n.Unary)
    b = expr("not a == 1 and b < 2 or c")
    assert b.op == "or" and b.left.op == "and"
    assert isinstance(b.left.left, n.Unary) and b.left.left.operand.op == "=="
    assert expr("(1 + 2) * 3").op == "*"


def test_calls_positional_and_keyword():
    (s,) = stmts("movej([0, 0, 0, 0, 0, 0], a=1.4, v=1.05, t=0.5)")
    call = s.expr
    assert isinstance(s, n.ExprStmt) and isinstance(call, n.Call)
    assert call.func == "movej" and len(call.args) == 1
    assert [k for k, _ in call.kwargs] == ["a", "v", "t"]
    assert (call.line, call.col) == (2, 3)


def test_call_spanning_lines():
    (s,) = stmts("textmsg(\"a\",", "    \"b\")")
    assert s.expr.func == "textmsg" and len(s.expr.args) == 2


def test_assignments():
    a, g, loc, idx = stmts("x = 1", "global y = 2", "local z = 3", "x[0] = 4")
    assert a == n.Assign(n.Name("x", 2, 3), n.Number(1, 2, 7), "", 2, 3)
    assert g.scope == "global" and g.target.id == "y"
    assert loc.scope == "local"
    assert isinstance(idx.target, n.Index)


def test_if_elif_else_while_and_control():
    (s,) = stmts("if x > 1:", "  y = 1", "elif x > 0:", "  y = 2", "else:", "  y = 3", "end")
    assert isinstance(s, n.If) and len(s.branches) == 2 and len(s.orelse) == 1
    (w,) = stmts("while i < 3:", "  i = i + 1", "  if i == 2:", "    break", "  end", "  continue", "end")
    assert isinstance(w, n.While) and isinstance(w.body[1].branches[0][1][0], n.Break)
    assert isinstance(w.body[2], n.Continue)
    (h,) = stmts("halt")
    assert isinstance(h, n.Halt)


def test_nested_def_with_defaults_and_return():
    (f,) = stmts("def f(a, b=2):", "  return a + b", "end")
    assert isinstance(f, n.FuncDef) and [p.name for p in f.params] == ["a", "b"]
    assert f.params[1].default == n.Number(2, 2, 14)
    assert isinstance(f.body[0], n.Return)
    (g,) = stmts("def g():", "  return", "end")
    assert g.body[0].value is None


def test_comments_blank_lines_and_polyscope_labels():
    src = "# leading comment\n\ndef prog():  # trailing\n  $ 1 \"Robot Program\"\n\n  x = 1 # set x\nend\n\n"
    prog = parse_program(src)
    assert prog.main.name == "prog" and len(prog.main.body) == 1


def test_tokens_carry_line_and_column():
    toks = tokenize("def f():\n  x = p[1, 2]\nend", "t")
    pose = next(t for t in toks if t.kind is Tok.POSE_OPEN)
    assert (pose.line, pose.col) == (2, 7)


def test_missing_paren_names_line_col_and_shows_the_line():
    err = syntax_error("def prog():\n  movej([0, 0, 0, 0, 0, 0], a=1.4\n  sleep(1)\nend\n")
    assert (err.line, err.col) == (3, 3)
    assert err.message.startswith("piece.script:3:3: expected ')'")
    assert "sleep(1)" in str(err) and "^" in str(err)
    assert isinstance(err, ScriptError)


@pytest.mark.parametrize(
    "src, line, col, fragment",
    [
        ("def prog():\n  x = 1 +\nend\n", 2, 10, "expected an expression"),
        ("def prog():\n  x = 1\n", 3, 1, "expected 'end' closing the 'def' on line 1"),
        ("def prog():\n  if x:\n    y = 1\nend\n", 5, 1, "closing the 'def'"),
        ("def prog():\n  x = p[1, 2, 3]\nend\n", 2, 7, "a pose p[...] has 6 elements, this one has 3"),
        ("def prog():\n  x = 1.2.3\nend\n", 2, 10, "expected end of line"),
        ("def prog():\n  x = 12abc\nend\n", 2, 7, "malformed number"),
        ("def prog():\n  x = \"open\nend\n", 2, 7, "unterminated string"),
        ("def prog():\n  x = 1 ? 2\nend\n", 2, 9, "unexpected character '?'"),
        ("def prog():\n  1 + 2 = x\nend\n", 2, 3, "cannot assign"),
        ("def prog():\n  f(a=1, 2)\nend\n", 2, 10, "positional argument after a keyword"),
        ("def prog():\n  f(a=1, a=2)\nend\n", 2, 10, "given twice"),
        ("def prog():\n  x = a < b < c\nend\n", 2, 13, "cannot be chained"),
        ("def prog():\n  break\nend\n", 2, 3, "'break' outside a while loop"),
        ("def prog():\n  thread t():\n  end\nend\n", 2, 3, "threads ('thread') are not supported"),
        ("x = 1\n", 1, 1, "expected 'def'"),
        ("def prog():\nend\nx = 1\n", 3, 1, "expected end of file"),
        ("def prog():\n  def f(a=1, b):\n  end\nend\n", 2, 14, "without a default"),
        ("def prog():\n  while x\n  end\nend\n", 2, 10, "expected ':'"),
    ],
)
def test_syntax_errors(src, line, col, fragment):
    err = syntax_error(src)
    assert (err.line, err.col) == (line, col), err.message
    assert fragment in err.message
    assert err.message.startswith(f"piece.script:{line}:{col}: ")


def test_socket_format_accepts_the_emitted_layout():
    check_socket_format("def prog():\n  # header\n\n  x = 1\nend\n")


@pytest.mark.parametrize(
    "src, line, col, fragment",
    [
        ("  def prog():\n  x = 1\nend\n", 1, 1, "first line must be 'def name():'"),
        ("def prog():\nx = 1\nend\n", 2, 1, "indented by at least one space"),
        ("def prog():\n  x = 1\n  end\n", 3, 1, "last line must be 'end'"),
        ("def prog():\r\n  x = 1\nend\n", 1, 12, "carriage return"),
        ("def prog():\n  textmsg(\"\u266a\")\nend\n", 2, 12, "non-ASCII character"),
    ],
)
def test_socket_format_errors(src, line, col, fragment):
    with pytest.raises(URScriptSyntaxError) as info:
        check_socket_format(src, path="piece.script")
    assert (info.value.line, info.value.col) == (line, col) and fragment in info.value.message


# -- inputs built to exhaust time, memory or the stack (issue #10: any script under 10 MB) --
BIG = 10_000_000  # characters: the size bound verify and upload are held to


def prog_of(body: str) -> str:
    return "def prog():\n" + body + "\nend\n"


@pytest.mark.parametrize(
    "src, line, col, fragment",
    [
        (prog_of("  x = " + "(" * BIG), 2, 7 + MAX_NESTING, "brackets nested more than 100 deep"),
        (prog_of("  x = " + "[" * BIG), 2, 7 + MAX_NESTING, "brackets nested more than 100 deep"),
        (prog_of("  x = " + "p[" * (BIG // 2)), 2, 7 + 2 * MAX_NESTING, "brackets nested more than 100 deep"),
        (prog_of("  f(" + "g(" * BIG), 2, 4 + 2 * MAX_NESTING, "brackets nested more than 100 deep"),
        (prog_of("  x = " + "9" * BIG), 2, 7, "is longer than 100 characters"),
        (prog_of("  x = 0." + "1" * BIG), 2, 7, "is longer than 100 characters"),
        (prog_of('  x = "' + "a" * BIG), 2, 7, "unterminated string"),
    ],
    ids=["parens", "brackets", "poses", "calls", "integer", "float", "string"],
)
def test_a_10_mb_line_is_one_syntax_error_at_its_place(src, line, col, fragment):
    err = syntax_error(src)
    assert (err.line, err.col) == (line, col) and fragment in err.message
    assert "\n" not in err.one_line() and len(err.one_line()) < 300
    assert len(str(err)) < 600  # the source line is shown around the column, not whole


@pytest.mark.parametrize(
    "body, fragment",
    [
        ("  x = " + "- " * 150 + "1", "nested more than 100 deep"),
        ("  x = " + "not " * 150 + "1", "nested more than 100 deep"),
        ("  if True:\n" * 150, "nested more than 100 deep"),
        ("  while True:\n" * 150, "nested more than 100 deep"),
        ("  def f():\n" * 150, "nested more than 100 deep"),
        ("  x = " + "(1 + " * 99 + "1" + ")" * 99 + " + " + "[" * 2 + "1" + "]" * 2, "nested more than 100 deep"),
    ],
    ids=["minus", "not", "if", "while", "def", "mixed"],
)
def test_deep_nesting_is_a_syntax_error_not_a_recursion_error(body, fragment):
    err = syntax_error(prog_of(body))
    assert fragment in err.message and err.line >= 2


def test_nesting_up_to_the_cap_parses():
    depth = MAX_NESTING - 2  # the statement's own expression is one level; the 'def' block another
    e = expr("(" * depth + "1" + ")" * depth)
    assert e == n.Number(1, 2, 7 + depth)
    (s,) = stmts("x = " + "- " * (MAX_NESTING - 3) + "y")
    assert isinstance(s.value, n.Unary)


@pytest.mark.parametrize(
    "body",
    [
        "  x=1\n" * (BIG // 6),  # very many tiny statements
        "  x = " + "-" * BIG + "1",  # ten million operators on one line
    ],
    ids=["statements", "operators"],
)
def test_more_tokens_than_the_cap_is_one_syntax_error(body):
    err = syntax_error(prog_of(body))
    assert f"more than {MAX_TOKENS:,} tokens" in err.message
    assert len(str(err)) < 600


def test_compiled_programs_of_10_mb_stay_under_the_token_cap():
    # Emitted programs have about 0.2 tokens a byte (comments have none): 10 MB of any golden
    # is well under the cap, so the cap refuses no script the compiler writes.
    goldens = sorted((Path(__file__).parents[1] / "golden").glob("*.script"))
    assert goldens
    for path in goldens:
        text = path.read_text()
        assert len(tokenize(text, path.name)) / len(text) * BIG < 0.6 * MAX_TOKENS, path.name


def test_socket_format_finds_a_refused_character_on_a_long_line():
    src = "def prog():\n  x = 1\n  y = \"" + "a" * 100_000 + "\r\"\nend\n"
    with pytest.raises(URScriptSyntaxError) as info:
        check_socket_format(src, path="piece.script")
    assert (info.value.line, info.value.col) == (3, 100_008) and "carriage return" in info.value.message


# -- chains: the tree grows deeper without nesting (every walk of it recurses on its depth) --
@pytest.mark.parametrize(
    "rhs, col",
    [
        ("1+" * 100_000 + "1", 7 + 2 * 99 + 1),  # the 100th '+' makes a tree 101 deep
        ("[1]" + "[0]" * 100_000, 7 + 3 * 99),  # [1] is 2 deep; the 99th index makes it 101
        ("+".join(["(" + "+".join(["1"] * 300) + ")"] * 300), 7 + 1 + 2 * 99 + 1),
        ("(" + "1+" * 60 + "1)" + "+1" * 40, 7 + len("(" + "1+" * 60 + "1)") + 2 * 39),  # 61 deep, +40
        ("-(" + "1+" * 99 + "1)", 7),  # the '-' around a chain at the cap
        ("not (" + "1+" * 99 + "1)", 7),
        ("f(" + "1+" * 99 + "1)", 7),
    ],
    ids=["sum", "index", "sum_of_sums", "sum_in_a_sum", "minus", "not", "call"],
)
def test_a_chain_deeper_than_the_cap_is_one_syntax_error(rhs, col):
    err = syntax_error(prog_of("  x = " + rhs))
    assert (err.line, err.col) == (2, col), err.message
    assert f"more than {MAX_EXPR_DEPTH} operations deep" in err.message
    assert "\n" not in err.one_line() and len(str(err)) < 600


def test_chains_up_to_the_cap_parse():
    e = expr("1+" * (MAX_EXPR_DEPTH - 1) + "1")
    for _ in range(MAX_EXPR_DEPTH - 1):  # left-associative: the spine runs down the left
        assert isinstance(e, n.Binary) and e.right == n.Number(1, 2, e.col + 1)
        e = e.left
    assert e == n.Number(1, 2, 7)
    assert isinstance(expr("(" + "1+" * 60 + "1)" + "+1" * 39), n.Binary)
    assert isinstance(expr("x" + "[0]" * (MAX_EXPR_DEPTH - 1)), n.Index)


def test_a_function_records_how_deep_its_body_nests():
    shallow, deep = (s for s in stmts("def f():", "  return 1", "end", "def g():", "  if True:",
                                      "    return " + "1+" * 50 + "1", "  end", "end"))
    assert deep.depth >= shallow.depth + 51  # one block and 50 operators deeper


# -- data lines (NUMBERS runs): one array per list, the values and types the literals read --------
@pytest.mark.parametrize(
    "lines, values, kind",
    [
        (["1.5, -2.0, 3e-3,", "-0.000001, 10.0"], [1.5, -2.0, 0.003, -1e-06, 10.0], "float64"),
        (["12, 3, 4,", "-1"], [12, 3, 4, -1], "int64"),
        (["1.5, 2,", "-3"], [1.5, 2, -3], "tuple"),  # a mix: each as written
        (["9223372036854775808, 1"], [9223372036854775808, 1], "tuple"),  # beyond int64
    ],
    ids=["floats", "ints", "mixed", "big_int"],
)
def test_a_data_list_keeps_its_literals_values_and_types(lines, values, kind):
    (s,) = stmts("x = [", *(f"    {ln}" for ln in lines), "  ]")
    e = s.value
    assert isinstance(e, n.NumberList)
    got = e.items()
    assert got == values and [type(v) for v in got] == [type(v) for v in values]
    assert (type(e.values).__name__ if kind == "tuple" else e.values.dtype.name) == kind
    # the same list written on one line is read item by item (no run): the same values
    (one,) = stmts("x = [" + " ".join(lines) + "]")
    assert [i.value for i in one.value.items] == values
