"""Motion IR -> URScript text through jinja2 templates.

One Environment (StrictUndefined: a misspelt variable must fail, not print
nothing into a robot program); numbers, poses and all text that reaches a
comment are formatted by the Python filters below, never in templates.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import jinja2
import numpy as np

from compiler import __version__, contract
from compiler.backend.header import seal
from compiler.backend.spline_source import KNOT_ITEMS, MARK_ITEMS, helper_source
from compiler.errors import BackendError, Diagnostic, Level, sanitise_line
from compiler.ir.motion import Comment, Mark, MotionProgram, Move, MoveKind, Trajectory, Wait
from compiler.resources import data_dir

# Programs beyond this many lines are reported: UR controllers compile a
# script before running it, and users report long compile pauses and
# sluggish pendants with programs of tens of thousands of lines (no official
# limit is published). The threshold is deliberately conservative.
MAX_SCRIPT_LINES = 20_000
MAX_COMMENT_CHARS = 100
# Numbers in one URScript list literal at most. UR publishes no limit (lists have a fixed capacity, set
# when the list is made; FACTS.md "Continuous motion"): a conservative bound, so a trajectory's data
# goes to the robot in chunks of this many numbers, one function call each.
MAX_LIST_ITEMS = 500

MAX_HEADER_CHARS = 2000

_ENV: jinja2.Environment | None = None


def fmt_num(x: float, digits: int = 6) -> str:
    """Fixed-point, trailing zeros trimmed, no '-0': deterministic across platforms."""
    x = float(x)
    if not np.isfinite(x):
        raise BackendError(f"non-finite number {x} cannot be written to a robot program")
    return _trimmed(f"{x:.{digits}f}")


def _trimmed(fixed: str) -> str:
    """Fixed-point text without trailing zeros, and never '-0'."""
    s = fixed.rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def fmt_floats(a: np.ndarray, digits: int = 6) -> list[str]:
    """fmt_num of every element of a (any shape, flattened), always with a decimal point (a URScript
    list holds one type, so data lists are all floats); one finiteness check for all of them."""
    a = np.asarray(a, dtype=float).ravel()
    if not np.all(np.isfinite(a)):
        raise BackendError("non-finite number cannot be written to a robot program")
    texts = (_trimmed(f"{x:.{digits}f}") for x in a.tolist())
    return [t if "." in t else t + ".0" for t in texts]


def fmt_vec(v, digits: int = 6) -> str:
    return "[" + ", ".join(fmt_num(x, digits) for x in v) + "]"


def fmt_pose(v) -> str:
    return "p" + fmt_vec(v)


def sanitise_comment(text, max_chars: int = MAX_COMMENT_CHARS) -> str:
    """Text safe inside a `#` comment: printable ASCII, one line, bounded length.

    Every comment passes through here, so text from a MIDI file (track names,
    lyrics, markers) can never start a new line of code. Diagnostics use the same
    sanitiser for file names."""
    return sanitise_line(text, max_chars)


def header_value(text) -> str:
    """A header field: sanitised like a comment; long machine fields (the recipe) stay whole."""
    return sanitise_comment(text, MAX_HEADER_CHARS)


def program_name(stem: str) -> str:
    """A safe URScript identifier from a file name: [a-z0-9_], starting with a letter."""
    base = re.sub(r"[^a-z0-9_]+", "_", stem.lower()).strip("_")[:40] or "piece"
    return f"cellocc_{base}"


def environment() -> jinja2.Environment:
    """The one template environment, shared by the compiler and the tests."""
    global _ENV
    if _ENV is None:
        env = jinja2.Environment(
            loader=jinja2.FileSystemLoader(str(data_dir("templates"))),
            undefined=jinja2.StrictUndefined,
            trim_blocks=True,
            lstrip_blocks=True,
            keep_trailing_newline=True,
            autoescape=False,
        )
        env.filters.update(num=fmt_num, vec=fmt_vec, pose=fmt_pose, comment=sanitise_comment,
                           header=header_value)
        _ENV = env
    return _ENV


@dataclass(frozen=True, slots=True)
class _Op:
    """A flattened instruction for the template: `op` selects its branch."""

    op: str
    args: dict


def _ops(prog: MotionProgram) -> list[_Op]:
    ops = []
    note: int | None = None  # the note register holds a value between marks: written only when it changes
    for ins in prog.instrs:
        if isinstance(ins, Move):
            target = fmt_pose(ins.pose_target) if ins.kind is MoveKind.MOVEL else fmt_vec(ins.q_target_rad)
            ops.append(_Op(ins.kind.value, {"target": target, "a": fmt_num(ins.accel, 4),
                                            "v": fmt_num(ins.speed, 5),
                                            "t": fmt_num(ins.duration_ticks * prog.period_s)}))
        elif isinstance(ins, Wait):
            ops.append(_Op("sleep", {"t": fmt_num(ins.duration_ticks * prog.period_s)}))
        elif isinstance(ins, Mark):
            ops.append(_Op("mark", {"note": None if ins.note_index == note else ins.note_index, "event": ins.event}))
            note = ins.note_index
        elif isinstance(ins, Comment):
            ops.append(_Op("comment", {"text": ins.text}))
        elif isinstance(ins, Trajectory):
            ops.append(_Op("comment", {"text": f"{ins.label}: {ins.n_segments} quintic segments, "
                                               f"{ins.duration_ticks * prog.period_s:.3f} s, {len(ins.marks)} marks"}))
            ops += [_Op("spline", c) for c in spline_chunks(ins)]
            if ins.marks:
                note = ins.marks[-1].note_index
        else:
            raise BackendError(f"no template for {type(ins).__name__}")
    return ops


def spline_chunks(tr: Trajectory, max_items: int = MAX_LIST_ITEMS) -> list[dict]:
    """The trajectory as calls of the script's `cellocc_spline(d, m)`, each within max_items numbers a list.

    A chunk's `knots` (d, floats) start with the knot it starts from (ticks 0: its qd and qdd begin the
    first segment; its q is not used, the script starts from the controller's target position), then
    one row per knot it reaches. Its `marks` (m, ints) are the marks inside its ticks, measured from
    the chunk's start, then -1. So each call stands alone: no state passes between calls."""
    steps = [f"{int(n)}.0" for n in np.diff(tr.knot_ticks, prepend=0)]
    flat = fmt_floats(np.concatenate([tr.q_rad, tr.qd_rad_s, tr.qdd_rad_s2], axis=1))
    states = [", ".join(flat[k * 18:(k + 1) * 18]) for k in range(len(tr.knot_ticks))]
    max_knots = max_items // KNOT_ITEMS - 1
    max_marks = (max_items - 1) // MARK_ITEMS
    if max_knots < 1 or max_marks < 1:
        raise BackendError(f"internal error: {max_items} numbers a list cannot hold a spline chunk")
    marks = [(m.tick - tr.start_tick, m.note_index, m.event) for m in tr.marks]
    chunks, k0, mi = [], 0, 0
    while k0 < tr.n_segments:
        k1 = min(k0 + max_knots, tr.n_segments)
        t0 = int(tr.knot_ticks[k0])
        # fewer knots if the marks inside them would not fit one list
        while k1 > k0 + 1 and sum(1 for m in marks[mi:] if m[0] < tr.knot_ticks[k1]) > max_marks:
            k1 -= 1
        t1 = int(tr.knot_ticks[k1])
        inside = [m for m in marks[mi:] if m[0] < t1]
        if len(inside) > max_marks:
            raise BackendError(f"{sanitise_comment(tr.label)}: {len(inside)} marks inside one segment; at most "
                               f"{max_marks} fit a chunk")
        mi += len(inside)
        table = [str(x) for t, note, event in inside for x in (t - t0, note, event)] + ["-1"]
        knots = [f"0.0, {states[k0]}"] + [f"{steps[k]}, {states[k]}" for k in range(k0 + 1, k1 + 1)]
        chunks.append({"knots": knots, "marks": ", ".join(table)})
        k0 = k1
    return chunks


def event_lines() -> list[str]:
    """The header's `# event:` lines: the whole contract table, so a reader needs nothing else."""
    return [contract.header_line(e) for e in contract.EVENTS]


def render(prog: MotionProgram, header: list[tuple[str, str]], events, notes, diags: list[Diagnostic],
           *, max_lines: int = MAX_SCRIPT_LINES, refuse_large: bool = False) -> str:
    """The complete script text (ASCII, `def`/`end`, every inner line indented)."""
    tmpl = environment().get_template("program.script.j2")
    ops = _ops(prog)
    text = tmpl.render(
        splines=any(o.op == "spline" for o in ops), spline_helpers=helper_source(),
        name=prog.name, header_version=contract.HEADER_VERSION, header=header, events=events, notes=notes,
        note_columns=" ".join(contract.NOTE_COLUMNS),
        tcp=fmt_pose(prog.tcp_pose), payload_kg=fmt_num(prog.payload_kg), cog=fmt_vec(prog.payload_cog_m),
        reg_note=contract.REGISTER_NOTE_INDEX, reg_event=contract.REGISTER_EVENT, ops=[(o.op, o.args) for o in ops],
    )
    text = seal(text)
    _check_structure(text)
    n_lines = text.count("\n")
    if n_lines > max_lines:
        msg = (f"the program has {n_lines} lines, more than the {max_lines} that UR controllers handle "
               "comfortably (long compile pauses)")
        if refuse_large:
            raise BackendError(msg + "; remove --refuse-large or split the piece")
        diags.append(Diagnostic(Level.WARNING, "large-program", msg))
    return text


def _check_structure(text: str) -> None:
    """The socket/pendant rules: `def name():` in column 1, all else indented, `end` last, ASCII."""
    try:
        text.encode("ascii")
    except UnicodeEncodeError as exc:
        raise BackendError(f"internal error: non-ASCII character at offset {exc.start} of the program") from None
    lines = text.split("\n")
    if lines[-1] == "":
        lines = lines[:-1]
    if not re.fullmatch(r"def [a-z][a-z0-9_]*\(\):", lines[0]) or lines[-1] != "end":
        raise BackendError("internal error: the program is not a single def ... end block")
    for i, line in enumerate(lines[1:-1], start=2):
        if not line.startswith(" "):
            raise BackendError(f"internal error: line {i} of the program is not indented")


__all__ = ["render", "environment", "event_lines", "spline_chunks", "fmt_floats", "fmt_num", "fmt_pose", "fmt_vec",
           "sanitise_comment", "program_name", "__version__"]
