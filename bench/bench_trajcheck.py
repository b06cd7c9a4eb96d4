"""What checking continuous trajectories costs: `.venv/bin/python bench/bench_trajcheck.py [SCORE]`.

Lowering does not emit Trajectory yet, so the trajectories are made by hand (tests/trajcheck/programs.py):
every stroke of the compiled score replayed as a rest-to-rest spline along its own line (knots every
20 ms), and tests/spline's TOPP-RA path (the safe pose, across A and D and back, 1 rad/s, 4 rad/s^2).
Prints, per second of motion, the time of the limit checks (exact extrema, TCP speed and torques)
and of the clearance check, and the whole check_motion with and without the trajectories, beside
a calibration loop. Figures, not assertions.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_compile import calibration_s  # noqa: E402

from compiler.checks import (_note_at, check_motion, check_trajectories, trajectories_clearance,  # noqa: E402
                             trajectories_extrema)
from compiler.driver import compile_score  # noqa: E402
from compiler.ir.motion import Move, Trajectory  # noqa: E402
from compiler.planning import Planner  # noqa: E402
from compiler.resources import default_target  # noqa: E402
from compiler.rig import load_rig  # noqa: E402
from tests.spline.trajectories import rig_joint_path, toppra_trajectory  # noqa: E402
from tests.trajcheck.programs import stroke_as_trajectory  # noqa: E402


def strokes_as_trajectories(prog, model):
    i = 0
    while i < len(prog.instrs):
        ins = prog.instrs[i]
        if isinstance(ins, Move) and " stroke " in ins.label:
            prog = stroke_as_trajectory(prog, model, i)
        i += 1
    return prog


def per_second(trs, prog, res, pl, rig) -> tuple[float, float, float, float]:
    """(seconds of motion, limit checks [ms per s of motion], of which the extrema, clearance [ms/s]),
    every trajectory in one batch as check_motion runs them."""
    note_at, dt = _note_at(prog), prog.period_s
    motion = sum(t.duration_ticks for t in trs) * dt
    t0 = time.perf_counter()
    exts = trajectories_extrema(trs, dt)
    t_ext = time.perf_counter() - t0
    t0 = time.perf_counter()
    check_trajectories(trs, dt, pl, rig, note_at, res.performance)
    t_lim = time.perf_counter() - t0
    t0 = time.perf_counter()
    trajectories_clearance(pl.body, trs, dt, exts=exts)
    t_clear = time.perf_counter() - t0
    return motion, 1000 * t_lim / motion, 1000 * t_ext / motion, 1000 * t_clear / motion


def main() -> None:
    score = sys.argv[1] if len(sys.argv) > 1 else "scores/twinkle.mid"
    print(f"calibration loop: {calibration_s():.2f} s")
    res = compile_score(score)
    rig = load_rig(default_target())
    pl = Planner(rig, "default")
    splined = strokes_as_trajectories(res.motion, pl.model)
    trs = [i for i in splined.instrs if isinstance(i, Trajectory)]
    check_motion(res.motion, res.performance, pl, rig)  # the planner's caches, as in a compile
    t0 = time.perf_counter()
    check_motion(res.motion, res.performance, pl, rig)
    t_moves = time.perf_counter() - t0
    t0 = time.perf_counter()
    check_motion(splined, res.performance, pl, rig)
    t_all = time.perf_counter() - t0
    motion, lim, ext, clear = per_second(trs, splined, res, pl, rig)
    segs = sum(t.n_segments for t in trs)
    print(f"{score}: {len(trs)} strokes as trajectories, {motion:.1f} s of motion, {segs} segments")
    print(f"  limits {lim:.1f} ms per s of motion (exact extrema {ext:.1f}), clearance {clear:.1f} ms/s")
    print(f"  check_motion: {t_moves:.2f} s with the strokes as moves, {t_all:.2f} s as trajectories")
    transfer = toppra_trajectory(rig_joint_path(rig, pl.model), 1.0, 4.0)
    motion, lim, ext, clear = per_second([transfer], res.motion, res, pl, rig)
    print(f"TOPP-RA transfer path: {motion:.2f} s, {transfer.n_segments} segments: limits {lim:.1f} ms/s "
          f"(extrema {ext:.1f}), clearance {clear:.1f} ms/s")
    print(f"calibration loop: {calibration_s():.2f} s")


if __name__ == "__main__":
    main()
