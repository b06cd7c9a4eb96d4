"""Golden IR of the shipped MusicXML scores after the frontend and after bowing (the étude with --chords double).

    .venv/bin/python tests/musicxml/golden_ir.py      # rewrite tests/musicxml/golden/*.txt (review the diff)
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from compiler.frontend.musicxml import read_musicxml  # noqa: E402
from compiler.ir.dump import dump_performance, dump_score  # noqa: E402
from compiler.passes.bowing import AssignBowing  # noqa: E402
from compiler.passes.strings import AssignStrings  # noqa: E402
from compiler.resources import default_target  # noqa: E402
from compiler.rig import load_rig  # noqa: E402
from compiler.passes.base import PassContext, run_pass  # noqa: E402

# relative paths, as the dump prints them -> the chords option each is read with
SCORES = {"scores/twinkle_bowed.musicxml": "error", "scores/etude_open_strings.musicxml": "double"}
GOLDEN = Path(__file__).resolve().parent / "golden"


def dumps() -> dict[str, str]:
    """{file name: text} of each score's IR after the frontend and after bowing."""
    rig = load_rig(default_target())
    out = {}
    for path, chords in SCORES.items():
        score, diags = read_musicxml(path, chords=chords, limits=rig.score_limits)
        ctx = PassContext(rig, "default")
        perf = run_pass(AssignBowing(), run_pass(AssignStrings(), score, ctx, diags, verify=False), ctx, diags,
                        verify=False)
        stem = Path(path).stem
        out[f"{stem}.frontend.txt"] = dump_score(score)
        out[f"{stem}.bowing.txt"] = dump_performance(perf)
    return out


if __name__ == "__main__":
    import os

    os.chdir(ROOT)
    for name, text in dumps().items():
        (GOLDEN / name).write_text(text)
        print(f"wrote tests/musicxml/golden/{name}")
