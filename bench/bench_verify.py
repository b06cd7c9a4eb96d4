"""`cellocc verify`: real-time factor on a two-minute piece, and peak memory against program length.

Speed: Twinkle compiled at a quarter of its tempo (about 2 minutes of
program), with each --motion (moves, legato: about 20 times the script), verified a few times
after one warm-up; prints the best run's
factor and where the time goes (the interpreter's replay vs verify's own
checks), and the median run's factor (the machine may be shared, so a
pure-Python calibration loop is timed before and after, as in
bench_compile.py). --script verifies an already compiled script instead;
--margin also times the calibration margin (one replay, every shift measured).

Memory: the synthetic score of bench_compile.py (open strings at 50 bpm) with
--notes notes each (default 1,000, 3,000 and 10,000), compiled at --syn-scale
(0.79, the tempo scale the compiler proposes for it: every onset holds), then
compiled with the last --motion, verified in a fresh process each: its peak RSS (ru_maxrss, the whole process:
Python, numpy, MuJoCo) and, with --tracemalloc, the peak of Python and numpy
allocations (slower). With --tempi, the memory figures are of --score compiled at each tempo scale
instead (a legato script's knots grow with the program). Figures, not assertions. Run:
    .venv/bin/python bench/bench_verify.py [--runs N] [--notes 1000,3000,10000] [--skip-speed|--skip-memory]
    .venv/bin/python bench/bench_verify.py --motion legato --skip-speed --tempi 1,0.25,0.125 --tracemalloc
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from bench_compile import calibration_s, synthetic  # noqa: E402

from compiler.driver import CompileOptions, compile_score  # noqa: E402
from compiler.rig import load_rig  # noqa: E402


def _verifier():
    from compiler.sim.verify import Verifier

    rig = load_rig(REPO / "targets" / "ur5e_cello.yaml")
    return Verifier(rig.raw, rig.path)


def speed(args) -> None:
    t0 = time.perf_counter()
    verifier = _verifier()
    print(f"start-up (scene, models): {time.perf_counter() - t0:.3f} s")
    if args.script:
        _speed(args, verifier, Path(args.script).read_text(), Path(args.script).name)
        return
    for motion in args.motion.split(","):
        script = compile_score(args.score, CompileOptions(tempo_scale=args.tempo_scale, motion=motion)).script
        _speed(args, verifier, script, f"{Path(args.score).name} at tempo scale {args.tempo_scale:g}, "
               f"--motion {motion} ({len(script) / 1e3:.0f} KB)")


def _speed(args, verifier, script: str, name: str) -> None:
    verifier.verify(script, "bench.script")  # warm-up
    reports, cpu = [], []
    for _ in range(args.runs):  # CPU time beside the wall time: on a shared machine the wall time waits for a core
        c0 = time.process_time()
        reports.append(verifier.verify(script, "bench.script").report)
        cpu.append(time.process_time() - c0)
    best = min(reports, key=lambda r: r["compute_s"])
    b = best["compute_breakdown_s"]
    print(f"{name}: {best['duration_s']:.1f} s of program, "
          f"{best['samples']} samples, {best['collision_checks']} MuJoCo checks")
    print(f"verified in {best['compute_s']:.3f} s: replay {b['replay']:.3f} s, checks {b['checks']:.3f} s")
    print(f"realtime factor {best['realtime_factor']:.0f}x (checks alone {best['duration_s'] / b['checks']:.0f}x), "
          f"median of {args.runs} runs {statistics.median(r['realtime_factor'] for r in reports):.0f}x; "
          f"in CPU time {min(cpu):.3f} s, {best['duration_s'] / min(cpu):.0f}x (best run); ok={best['ok']}")
    print(f"sound: each note at least {best['min_sounding_fraction']:.1%} of its length (median "
          f"{best['median_sounding_fraction']:.1%}), force {best['min_force_n']}-{best['max_force_n']} N")
    if args.margin:
        t0 = time.perf_counter()
        result, margin = verifier.calibration_margin(script, "bench.script")
        print(f"--margin: {time.perf_counter() - t0:.2f} s for one replay and {margin.evaluations} shifted cellos "
              f"(verify alone {best['compute_s']:.2f} s): toward {margin.toward.margin_mm:.1f} mm, "
              f"away {margin.away.margin_mm:.1f} mm (0 both ways when the unmoved script fails: ok={result.ok})")


def child(script_path: str, trace_malloc: bool) -> None:
    """Verify one script in this (fresh) process; print a JSON line of figures."""
    verifier = _verifier()
    text = Path(script_path).read_text()
    if trace_malloc:
        import tracemalloc

        tracemalloc.start()
    r = verifier.verify(text, Path(script_path).name).report
    peak = None
    if trace_malloc:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    print(json.dumps({"ok": r["ok"], "samples": r["samples"], "duration_s": r["duration_s"],
                      "compute_s": r["compute_s"], "realtime_factor": r["realtime_factor"],
                      "maxrss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "tracemalloc_peak": peak}))


def memory(args) -> None:
    from compiler.frontend.midi_build import Track, build_midi

    with tempfile.TemporaryDirectory() as d:
        # The 10,000-note program lasts 5.8 h: past the shipped rig's 2 h score_limits.max_program_s.
        rig = Path(d) / "long_programs.yaml"
        shipped = (REPO / "targets" / "ur5e_cello.yaml").read_text()
        assert "  max_program_s: 7200.0\n" in shipped
        rig.write_text(shipped.replace("  max_program_s: 7200.0\n", "  max_program_s: 86400.0\n"))
        for n in (int(x) for x in args.notes.split(",")):
            mid, script = Path(d) / f"synthetic_{n}.mid", Path(d) / f"synthetic_{n}.script"
            build_midi([Track("synthetic", synthetic(n))], tempi=[(0, 50)]).save(str(mid))
            t0 = time.perf_counter()
            result = compile_score(mid, CompileOptions(target=str(rig), tempo_scale=args.syn_scale,
                                                       motion=args.motion.split(",")[-1]))
            script.write_text(result.script)
            t_compile = time.perf_counter() - t0
            cmd = [sys.executable, __file__, "--child", str(script)] + (["--tracemalloc"] if args.tracemalloc else [])
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            f = json.loads(out.strip().splitlines()[-1])
            peak = "" if f["tracemalloc_peak"] is None else f", tracemalloc peak {f['tracemalloc_peak'] / 1e6:.0f} MB"
            print(f"{n:6d} notes, --motion {args.motion.split(',')[-1]} ({len(result.script) / 1e6:.1f} MB, late "
                  f"{result.report['late_notes']}, compiled in {t_compile:.0f} s): "
                  f"{f['duration_s'] / 3600:.2f} h of program, {f['samples']:,} samples, verified in "
                  f"{f['compute_s']:.1f} s = {f['realtime_factor']:.0f}x real time, "
                  f"peak RSS {f['maxrss_kb'] / 1024:.0f} MB{peak}; ok={f['ok']}", flush=True)


def memory_tempi(args) -> None:
    """--score at each of --tempi with the last --motion (slower: a longer program of the same notes;
    under legato the script's knots grow with it), verified in a fresh process each."""
    motion = args.motion.split(",")[-1]
    with tempfile.TemporaryDirectory() as d:
        for scale in (float(x) for x in args.tempi.split(",")):
            script = Path(d) / f"tempo_{scale:g}.script"
            t0 = time.perf_counter()
            result = compile_score(args.score, CompileOptions(tempo_scale=scale, motion=motion))
            script.write_text(result.script)
            t_compile = time.perf_counter() - t0
            cmd = [sys.executable, __file__, "--child", str(script)] + (["--tracemalloc"] if args.tracemalloc else [])
            f = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])
            peak = "" if f["tracemalloc_peak"] is None else f", tracemalloc peak {f['tracemalloc_peak'] / 1e6:.0f} MB"
            print(f"{Path(args.score).name} at tempo scale {scale:g}, --motion {motion} "
                  f"({len(result.script) / 1e6:.2f} MB, compiled in {t_compile:.0f} s): {f['duration_s']:.0f} s of "
                  f"program, verified in {f['compute_s']:.2f} s = {f['realtime_factor']:.0f}x real time, "
                  f"peak RSS {f['maxrss_kb'] / 1024:.0f} MB{peak}; ok={f['ok']}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--motion", default="moves,legato",
                    help="motions timed (comma-separated); the memory figures take the last")
    ap.add_argument("--tempo-scale", type=float, default=0.25)
    ap.add_argument("--score", default=str(REPO / "scores" / "twinkle.mid"))
    ap.add_argument("--script", help="time this script instead of compiling --score")
    ap.add_argument("--notes", default="1000,3000,10000", help="synthetic program sizes for the memory figures")
    ap.add_argument("--syn-scale", type=float, default=0.79, help="tempo scale of the synthetic programs")
    ap.add_argument("--tempi", help="memory against length from --score at these tempo scales instead of the "
                                    "synthetic score (e.g. 1,0.25,0.125 with --motion legato)")
    ap.add_argument("--tracemalloc", action="store_true", help="also trace Python/numpy allocations (slower)")
    ap.add_argument("--margin", action="store_true", help="also time --margin on the speed script")
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--skip-memory", action="store_true")
    ap.add_argument("--child", metavar="SCRIPT", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.tracemalloc)
        return
    print(f"calibration: 5M Python additions in {calibration_s():.3f} s, load average "
          + " ".join(f"{x:.2f}" for x in os.getloadavg()), flush=True)
    if not args.skip_speed:
        speed(args)
    if not args.skip_memory:
        (memory_tempi if args.tempi else memory)(args)
    print(f"calibration: 5M Python additions in {calibration_s():.3f} s, load average "
          + " ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
