"""Scores under `--motion legato`: `.venv/bin/python bench/bench_legato.py SCORE... [--scale F] [--no-verify]`
prints per score the trajectories, rolls of crossings, late notes, the proposed tempo scale, the peak joint
acceleration (% of the cap), the rolls lifted, verify's min sounding fraction and max silence before a note,
and the compile and verify times with the load average. Any path works (e.g. a mirror's MIDI files, not
committed here). Figures, not assertions (README, "Legato")."""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from compiler.driver import CompileOptions, compile_score  # noqa: E402
from compiler.resources import default_target  # noqa: E402
from compiler.rig import load_rig  # noqa: E402
from compiler.sim.verify import Verifier  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scores", nargs="+")
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--no-verify", action="store_true")
    args = ap.parse_args()
    rig = load_rig(default_target())
    print(f"load average {os.getloadavg()[0]:.1f} {os.getloadavg()[1]:.1f} {os.getloadavg()[2]:.1f}")
    print("| score | trajectories | rolls / crossings | late | proposed scale | peak accel | rolls lifted "
          "| min sounding | max silence | verify | compile | verify time |")
    print("|---|" + "---|" * 11)
    for path in args.scores:
        t0 = time.perf_counter()
        res = compile_score(path, CompileOptions(motion="legato", tempo_scale=args.scale))
        t_compile = time.perf_counter() - t0
        r = res.report
        lifted = sum(1 for d in res.diagnostics if d.code == "legato-fallback" and "roll to" in d.message)
        moved = sum(1 for d in res.diagnostics if d.code == "legato-fallback" and "played with moves" in d.message)
        accel = r["max_joint_accel_rad_s2"] / max(rig.limits.joint_accel_max_rad_s2)
        cells = [Path(path).name, f"{r['trajectories']['count']} ({moved} phrases moves)",
                 f"{r['rolls']} / {r['crossings']}", str(r["late_notes"]),
                 "-" if r["max_tempo_scale"] is None else f"{r['max_tempo_scale']:.2f}", f"{accel:.0%}", str(lifted)]
        if args.no_verify:
            cells += ["-", "-", "-", f"{t_compile:.1f} s", "-"]
        else:
            t0 = time.perf_counter()
            out = Verifier(rig.raw, rig.path).verify(res.script, "score.script")
            t_verify = time.perf_counter() - t0
            notes = out.report["note_results"]
            silent = max((n["silent_before_s"] or 0.0) for n in notes)
            cells += [f"{out.report['min_sounding_fraction']:.3f}", f"{silent * 1000:.0f} ms",
                      "ok" if out.ok else f"FAIL ({len(out.failures)})", f"{t_compile:.1f} s", f"{t_verify:.1f} s"]
        print("| " + " | ".join(cells) + " |", flush=True)
    print(f"load average {os.getloadavg()[0]:.1f} {os.getloadavg()[1]:.1f} {os.getloadavg()[2]:.1f}")


if __name__ == "__main__":
    main()
