"""The bowing search's effect on the shipped scores: `.venv/bin/python bench/bowing_search_effect.py`.

Compiles each shipped score twice with the shipped rig, once with `bowing.unmarked: search` and once
with `alternate` (plain alternation; MODES=search runs one), and prints retakes, late notes, bow flips,
and down-bows on downbeats and on strong beats. Figures, not assertions (tests/bowsearch asserts
the retakes never rise).
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from compiler.driver import CompileOptions, compile_score  # noqa: E402
from compiler.resources import default_target  # noqa: E402

OPTIONS = {"etude_fast": {"tempo_scale": 0.22}}  # as tests/golden/regenerate.py


def rig_with(unmarked: str, folder: Path) -> str:
    data = yaml.safe_load(Path(default_target()).read_text())
    data["bowing"]["unmarked"] = unmarked
    out = folder / f"rig_{unmarked}.yaml"
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(out)


def main(stems: list[str]) -> None:
    scores = sorted(p for p in (ROOT / "scores").iterdir() if p.suffix in (".mid", ".musicxml"))
    if stems:
        scores = [p for p in scores if p.stem in stems]
    print(f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'score':18} {'mode':9} {'retakes':>7} {'late':>4} {'flips':>5} {'down/downbeats':>14} "
          f"{'down/strong':>11} {'bow changes':>11} {'max tempo':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        modes = [m for m in ("alternate", "search") if os.environ.get("MODES", "alternate,search").count(m)]
        rigs = {m: rig_with(m, Path(tmp)) for m in modes}
        for p in scores:
            for mode, rig in rigs.items():
                r = compile_score(p, CompileOptions(target=rig, **OPTIONS.get(p.stem, {}))).report
                b = r["bowing"]
                print(f"{p.stem:18} {mode:9} {r['retakes']:7d} {r['late_notes']:4d} {b['flipped_by_sizing']:5d} "
                      f"{b['down_on_downbeats']:>6d}/{b['downbeats']:<7d} {b['down_on_strong_beats']:>5d}/"
                      f"{b['strong_beats']:<5d} {r['bow_changes']:11d} {r['max_tempo_scale']!s:>9}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
