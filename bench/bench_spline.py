"""Size and replay speed of the spline backend: `.venv/bin/python bench/bench_spline.py [NOTES]`.

A continuous joint trajectory as long as bench_compile's synthetic 2,000-note score at 50 bpm (its
note lengths and rests), with a note-start and a note-end mark per note, at several knot spacings
(the planner is not wired to emit Trajectory yet, so the knots are of a smooth synthetic joint path,
not of real strokes). Prints the script's lines and bytes for each, the render and parse times, and
the interpreter's replay speed on the first REPLAY_S seconds (with the native run of the spline helper
and without it), beside a calibration loop. `bench_spline.py 2000 0.4` takes one spacing. Figures,
not assertions.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_compile import calibration_s, synthetic  # noqa: E402

from compiler import contract  # noqa: E402
from compiler.backend import urscript  # noqa: E402
from compiler.ir.motion import Mark, MotionProgram, Trajectory  # noqa: E402
from compiler.kinematics.ur5e import UR5eModel  # noqa: E402
from compiler.resources import default_target  # noqa: E402
from compiler.rig import load_rig  # noqa: E402
from compiler.sim.urscript import Controller, URScriptSyntaxError, parse_program  # noqa: E402

PERIOD_S = 0.002
BEAT_S = 60.0 / 50.0
SPACINGS_S = (0.4, 0.1, 0.02)
REPLAY_S = 10.0
NATIVE_REPLAY_S = 300.0  # the native run: long enough to time


def trajectory(notes, q0: np.ndarray, spacing_s: float) -> Trajectory:
    """Knots every spacing_s on q0 + A sin(w t) (joint-wise), at rest at both ends; marks at the notes."""
    end_s = (notes[-1][0] + notes[-1][1]) * BEAT_S
    ticks = np.unique(np.r_[np.arange(0, end_s, spacing_s) / PERIOD_S, end_s / PERIOD_S].round().astype(int))
    t = ticks * PERIOD_S
    A, w = np.array([0.05, 0.04, 0.06, 0.08, 0.05, 0.1]), np.array([0.7, 0.9, 1.3, 1.7, 1.1, 2.3])
    q = q0 + A * np.sin(w * t[:, None])
    qd = A * w * np.cos(w * t[:, None])
    qdd = -A * w**2 * np.sin(w * t[:, None])
    qd[[0, -1]] = qdd[[0, -1]] = 0.0
    marks = []
    for i, (on, dur, _) in enumerate(notes):
        for tick, code in ((round(on * BEAT_S / PERIOD_S), 3), (round((on + dur) * BEAT_S / PERIOD_S) - 1, 4)):
            if 0 <= tick < ticks[-1] and (not marks or tick >= marks[-1].tick):
                marks.append(Mark(tick, i, code, ""))
    return Trajectory(0, ticks, q, qd, qdd, tuple(marks), "bench")


def render(prog: MotionProgram) -> str:
    header = [("duration-s", f"{prog.end_tick * PERIOD_S:.6f}"), ("program-start-s", "0"),
              ("rtde-frequency-hz", "500"), ("rtde-fields", ",".join(contract.RTDE_FIELDS)),
              ("register-note-index", "24"), ("register-event", "25")]
    return urscript.render(prog, header, urscript.event_lines(), [], [], max_lines=10**9)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    spacings = tuple(float(x) for x in sys.argv[2].split(",")) if len(sys.argv) > 2 else SPACINGS_S
    rig = load_rig(default_target())
    model = UR5eModel.from_rig(rig.tool.tcp_pose, rig.tool.payload_kg, rig.tool.payload_cog_m)
    q0 = np.array(rig.safe_joints_rad)
    notes = synthetic(n)
    print(f"calibration loop: {calibration_s():.2f} s")
    for spacing in spacings:
        tr = trajectory(notes, q0, spacing)
        prog = MotionProgram("cellocc_bench", PERIOD_S, q0, rig.tool.tcp_pose, rig.tool.payload_kg,
                             rig.tool.payload_cog_m, 0, (tr,))
        t0 = time.perf_counter()
        text = render(prog)
        t_render = time.perf_counter() - t0
        t0 = time.perf_counter()
        try:
            parsed = parse_program(text)
            parse = f"parse {time.perf_counter() - t0:.2f} s"
        except URScriptSyntaxError as exc:
            parse = f"the interpreter refuses it: {exc.detail[:60]}"
        print(f"{n} notes, {tr.duration_ticks * PERIOD_S:.0f} s, knots every {spacing * 1000:.0f} ms: "
              f"{tr.n_segments} segments, {len(tr.marks)} marks -> {text.count(chr(10))} lines, "
              f"{len(text.encode()) / 1e6:.2f} MB, {text.count('cellocc_spline([')} chunks; "
              f"render {t_render:.2f} s, {parse}")
        if spacing == spacings[0]:
            first = parsed
    from compiler.sim.urscript.spline_native import warm

    warm()  # numba's import and the kernel's load: once per process, not the replay's
    for native in (True, False):
        ctl = Controller(first, model, q0, PERIOD_S, payload_kg=rig.tool.payload_kg,
                         payload_cog_m=rig.tool.payload_cog_m, native_splines=native)
        t0 = time.perf_counter()
        until_s = NATIVE_REPLAY_S if native else REPLAY_S
        while ctl.time_s < until_s and ctl.step_block() is not None:  # as verify steps it
            pass
        dt = time.perf_counter() - t0
        print(f"replay of the first {ctl.time_s:.0f} s ({'native' if native else 'interpreted'} spline helper): "
              f"{ctl.time_s / PERIOD_S / dt:.0f} ticks/s, {ctl.time_s / dt:.1f}x real time (error: {ctl.error})")


if __name__ == "__main__":
    main()
