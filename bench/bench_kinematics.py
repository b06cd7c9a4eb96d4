"""Timings of the kinematics and timing layers on the reference rig.

Run: .venv/bin/python bench/bench_kinematics.py
Prints FK/IK cost per pose (single calls and batches), ik_path for a
200-sample stroke, and TOPP-RA on a 10-waypoint crossing, with and without
the torque constraint. Medians over repeats.
"""
from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml

from compiler.kinematics.pose import interpolate_pose
from compiler.kinematics.ur5e import UR5eModel
from compiler.timing.limits import JointLimits
from compiler.timing.topp import fixed_duration, min_time

RIG = Path(__file__).resolve().parents[1] / "targets" / "ur5e_cello.yaml"


def median_s(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    rig = yaml.safe_load(RIG.read_text())
    model = UR5eModel.from_rig_dict(rig)
    limits = JointLimits.from_rig_dict(rig)
    safe = np.array(rig["safe_joints_rad"])
    a, c = rig["strings"]["A"], rig["strings"]["C"]

    rng = np.random.default_rng(0)
    Q = safe + rng.normal(scale=0.3, size=(2000, 6))
    T = model.fk_batch(Q)
    print(f"fk single           {median_s(lambda: model.fk(Q[0]), 2000) * 1e6:8.1f} us/pose")
    print(f"fk_batch (2000)     {median_s(lambda: model.fk_batch(Q), 20) / len(Q) * 1e6:8.2f} us/pose")
    print(f"ik_near single      {median_s(lambda: model.ik_near(T[0], Q[0]), 2000) * 1e6:8.1f} us/pose")
    print(f"ik_all_batch (2000) {median_s(lambda: model.ik_all_batch(T, Q), 20) / len(Q) * 1e6:8.2f} us/pose")
    print(f"ik_near_batch(2000) {median_s(lambda: model.ik_near_batch(T, Q), 20) / len(Q) * 1e6:8.2f} us/pose")
    print(f"jacobian single     {median_s(lambda: model.jacobian(Q[0]), 2000) * 1e6:8.1f} us")
    print(f"rnea single         {median_s(lambda: model.rnea(Q[0], Q[1], Q[2]), 2000) * 1e6:8.1f} us")
    print(f"rnea_batch (2000)   {median_s(lambda: model.rnea_batch(Q, Q, Q), 20) / len(Q) * 1e6:8.2f} us/sample")
    print(f"tcp_velocity (2000) {median_s(lambda: model.tcp_velocity_batch(Q, Q), 20) / len(Q) * 1e6:8.2f} us/sample")
    print(f"points_batch (2000) {median_s(lambda: model.points_batch(Q, np.zeros((2, 3))), 20) / len(Q) * 1e6:8.2f} "
          "us/pose (2 points)")

    stroke = interpolate_pose(a["frog"], a["tip"], np.linspace(0.0, 1.0, 200))
    q_frog = model.ik_near(a["frog"], safe)
    print(f"ik_path A stroke    {median_s(lambda: model.ik_path(stroke, q_frog), 50) * 1e3:8.2f} ms (200 samples)")

    q_a, q_c = q_frog, model.ik_near(c["frog"], safe)
    u = np.linspace(0.0, 1.0, 10)[:, None]
    crossing = q_a + u * (q_c - q_a) + np.sin(np.pi * u) * np.array([0.0, -0.3, -0.3, 0.2, 0.0, 0.0])
    for label, m in (("no torque", None), ("with torque", model)):
        res = min_time(crossing, limits, model=m)
        dt = median_s(lambda: min_time(crossing, limits, model=m), 20)
        print(
            f"min_time A->C 10 wp {label:12s} {dt * 1e3:7.2f} ms  T={res.duration_s:.3f} s "
            f"grid={res.gridpoints} peak qdd/limit={np.max(res.peak_qdd / limits.qdd_max):.3f}"
        )
    t_req = 1.5 * min_time(crossing, limits, model=model).duration_s
    dt = median_s(lambda: fixed_duration(crossing, limits, t_req, model=model), 10)
    print(f"fixed_duration A->C with torque   {dt * 1e3:7.2f} ms  T={t_req:.3f} s")


if __name__ == "__main__":
    main()
