"""Rebuild the golden scripts: `.venv/bin/python tests/golden/regenerate.py [STEM...]`.

Each shipped score is compiled with the default options and the shipped rig;
the test suite compares the compiler's output with these files byte for byte.
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from compiler.driver import compile_score  # noqa: E402
from compiler.fsutil import write_atomic  # noqa: E402

# etude_fast is written to be too fast for the arm; its golden is compiled at the
# tempo scale the compiler proposes for it. The open-string étude has double stops.
OPTIONS = {"etude_fast": {"tempo_scale": 0.23}, "etude_open_strings": {"chords": "double"}}


def golden_pairs():
    """(score, golden script) of every shipped score: scores/*.mid here, scores/*.musicxml beside their
    golden IR in tests/musicxml/golden (their notes' force changes along a note: hairpins, attacks)."""
    for mid in sorted((ROOT / "scores").glob("*.mid")):
        yield mid, ROOT / "tests" / "golden" / f"{mid.stem}.script"
    for xml in sorted((ROOT / "scores").glob("*.musicxml")):
        yield xml, ROOT / "tests" / "musicxml" / "golden" / f"{xml.stem}.script"


def main() -> None:
    from compiler.driver import CompileOptions

    only = set(sys.argv[1:])  # score stems to rewrite (all when none is named)
    for score, out in golden_pairs():
        if only and score.stem not in only:
            continue
        result = compile_score(score, CompileOptions(**OPTIONS.get(score.stem, {})))
        write_atomic(out, result.script)
        print(f"{out.relative_to(ROOT)}: {result.script.count(chr(10))} lines")


if __name__ == "__main__":
    main()
