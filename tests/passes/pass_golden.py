"""Per-pass golden IR (after xdsl's filecheck tests): for each pass of the registry and each case,
the IR text one pass is given and the IR text it makes, as the compile runs it (the sizing rounds
run strokes, crossings and timing more than once: the exact round's run is the one kept).

    .venv/bin/python tests/passes/pass_golden.py      # rewrite tests/passes/<pass>/<case>.txt (review the diff)
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from compiler.driver import CompileOptions, compile_score  # noqa: E402
from compiler.frontend.midi_build import Track, build_midi  # noqa: E402
from compiler.ir.dump import dump  # noqa: E402
from compiler.passes.registry import PASS_NAMES  # noqa: E402

HERE = Path(__file__).resolve().parent
# (onset_beat, duration_beats, pitch) at 120 bpm: D3, a crossing to A3 and back, a rest, a string skip to G2
CROSSINGS = ((0.0, 1.0, 50), (1.0, 0.5, 57), (1.5, 0.5, 50), (2.0, 1.0, 57), (4.0, 1.0, 43))
# the same in quarters: its three adjacent crossings roll with --motion legato, the skip lifts
ROLLS = ((0.0, 1.0, 50), (1.0, 1.0, 57), (2.0, 1.0, 50), (3.0, 1.0, 57), (5.0, 1.0, 43))
# (case, notes, options): rest-to-rest moves, and legato phrases with rolls
CASES = (("crossings_moves", CROSSINGS, {"motion": "moves"}),
         ("rolls_legato", ROLLS, {"motion": "legato"}))
SEPARATOR = "// ---- after ----\n"


def traces() -> dict[tuple[str, str], str]:
    """{(pass, case): text} of each pass's last run: a header, its input IR, SEPARATOR, its output IR."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        os.chdir(tmp)  # the score's path as the dump prints it: its bare name
        try:
            for case, notes, options in CASES:
                build_midi([Track("line", tuple(notes))]).save(f"{case}.mid")
                seen: dict[str, tuple] = {}
                compile_score(f"{case}.mid", CompileOptions(**options),
                              observe=lambda name, ir_in, ir_out, t0: seen.__setitem__(name, (ir_in, ir_out)))
                for name in PASS_NAMES:
                    ir_in, ir_out = seen[name]
                    before = f"path {ir_in}\n" if isinstance(ir_in, str) else dump(ir_in)
                    out[(name, case)] = (f"// pass {name}, case {case}: {options}\n" + before + SEPARATOR
                                         + dump(ir_out))
        finally:
            os.chdir(cwd)
    return out


def golden_path(name: str, case: str) -> Path:
    return HERE / name / f"{case}.txt"


if __name__ == "__main__":
    for (name, case), text in traces().items():
        path = golden_path(name, case)
        path.parent.mkdir(exist_ok=True)
        path.write_text(text)
        print(f"wrote {path.relative_to(ROOT)}")
