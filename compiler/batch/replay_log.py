"""Verify's replay written as the run log of `upload --log`: one implementation of the schema.

A verify sink (compiler.sim.verify.ChunkSink): every replayed sample, taken at the header's RTDE
frequency, becomes a row of `compiler.robot.run_log.Samples` as the emulator would publish it, and
goes through the same `Labeller` and `CsvLog` as a followed run, so columns, flags, labels and
number formats are those of `upload --log` (compiler.contract.LOG_COLUMNS).

The clock: a replayed sample k ends the program's frame k, at program time (k + 1) * period;
that is `timestamp_robot`, so the first sample (t0, the program's first frame, as
compiler.robot.onsets defines it) is at one period and `time_elapsed_sec` counts from it. An
uploaded log also holds the samples before the program starts and after it ends; a replay has
only the program's. TCP_force_* come from the emulator's own contact model
(compiler.robot.contact_wrench, issue 11) where this cellocc has it, else they are zero, as the
emulator without one publishes them.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import TextIO

import numpy as np
from numpy.typing import NDArray

from compiler.backend.header import ScriptHeader
from compiler.errors import ScriptError
from compiler.kinematics.pose import matrix_to_pose
from compiler.kinematics.ur5e import UR5eModel
from compiler.robot.run_log import CsvLog, Labeller, Samples, missing_motion_fields
from compiler.sim.replay import Trace

# actual_TCP_force (n, 6) [N, N m] of TCP poses (n, 6) [m, rad], 2 ms apart
Wrench = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def contact_wrench(rig, period_s: float) -> Wrench | None:
    """The emulator's actual_TCP_force for this rig (compiler.robot.contact_wrench), as a function of
    the TCP poses of a cellocc script (its set_tcp is the rig's TCP); None where this cellocc has
    no contact model or the rig no `cello:` section."""
    try:
        from compiler.robot.contact_wrench import ContactWrench
    except ModuleNotFoundError as exc:
        if exc.name != "compiler.robot.contact_wrench":
            raise
        return None
    cw = ContactWrench.from_rig(rig)
    if cw is None:
        return None
    tcp = np.asarray(rig.tool.tcp_pose, dtype=float)
    return lambda P: cw.wrench_base(P, np.broadcast_to(tcp, P.shape), period_s)


class ReplayLog:
    """Writes the replay's samples to `stream` as the run log; call it with each chunk."""

    def __init__(self, header: ScriptHeader, period_s: float, stream: TextIO, model: UR5eModel,
                 wrench: Wrench | None = None):
        ratio = 1.0 / (header.rtde_frequency_hz * period_s)
        self.step = int(round(ratio))
        if self.step < 1 or abs(ratio - self.step) > 1e-9:
            raise ScriptError(f"rtde-frequency-hz {header.rtde_frequency_hz:g} is not the control rate "
                              f"{1.0 / period_s:g} Hz divided by a whole number: the log cannot be sampled at it")
        self.labeller = Labeller(header)
        self.unlogged = frozenset(missing_motion_fields(header))
        self.log = CsvLog(stream)
        self.t0_s = period_s  # the program's first sample
        self.model = model
        self.wrench = wrench

    def __call__(self, tr: Trace, T_base_tcp: NDArray[np.float64], D: NDArray[np.float64]) -> None:
        first = (-tr.k0) % self.step  # samples k with k % step == 0, as the controller's RTDE rate
        idx = np.arange(first, tr.n, self.step)
        if len(idx) == 0:
            return
        # The TCP pose as the controller publishes it (compiler.sim.urscript.Controller: the model's
        # fk_batch; a cellocc script's set_tcp is the rig's TCP, so its correction is the identity),
        # not verify's T_base_tcp: that one comes from other arithmetic (compiler.solids.dh_frames),
        # 1e-16 away, which can tip the log's sixth decimal.
        P = matrix_to_pose(self.model.fk_batch(tr.q_rad[idx]))
        forces = self.wrench(P) if self.wrench is not None else np.zeros((len(idx), 6))
        # the target columns as upload logs them: empty where the header's recipe lacks the field
        tq = None if tr.target_q_rad is None or "target_q" in self.unlogged else tr.target_q_rad[idx]
        tqd = None if tr.target_qd_rad_s is None or "target_qd" in self.unlogged else tr.target_qd_rad_s[idx]
        samples = Samples(tr.time_s[idx], tr.q_rad[idx], tr.qd_rad_s[idx], P, forces, np.ones(len(idx)),
                          tr.note_index[idx].astype(np.int64), tr.event[idx].astype(np.int64), tq, tqd)
        self.log.write(self.labeller.lines(samples, self.t0_s, self.t0_s))
