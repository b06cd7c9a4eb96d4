"""`cellocc rig fit-motion`: a spline program played by `cellocc emulate` (a subprocess, real loopback
sockets) with a known dead time, logged by `cellocc upload --log`, fitted back; and what it refuses."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from compiler import contract
from compiler.ir.motion import Mark
from compiler.resources import default_target
from compiler.rig import load_rig
from compiler.sim.motion_fit import controller_rig_text, fit_motion, read_motion_log
from compiler.sim.rigfit import DEFAULT_REFERENCE
from compiler.sim.urscript import SpeedControlModel
from compiler.errors import RigError
from compiler.kinematics.ur5e import UR5eModel
from robot.conftest import spawn_emulator
from spline.trajectories import program, render, rig_joint_path, settle, toppra_trajectory


def _rig_with_dead_time(tmp_path: Path, ticks: int) -> Path:
    path = tmp_path / f"rig_dead{ticks}.yaml"
    path.write_text(default_target().read_text().rstrip("\n") + f"\ncontroller:\n  speedj_dead_time_ticks: {ticks}\n")
    return path


@pytest.fixture(scope="module")
def spline_script(tmp_path_factory) -> Path:
    """Safe pose -> A -> D -> safe pose in one TOPP-RA trajectory (2.5 s), between the approach and
    program-end marks, as one speedj spline."""
    rig = load_rig(default_target())
    arm = UR5eModel.from_rig(rig.tool.tcp_pose, rig.tool.payload_kg, rig.tool.payload_cog_m)
    tr = toppra_trajectory(rig_joint_path(rig, arm))
    wait = settle(tr)
    prog = program(rig.safe_joints_rad, (Mark(0, contract.NO_NOTE, contract.APPROACH.code, "approach"), tr, wait,
                                         Mark(wait.end_tick, contract.NO_NOTE,
                                              contract.PROGRAM_END.code, "end")),
                   rig.tool.tcp_pose, rig.tool.payload_kg, rig.tool.payload_cog_m)
    path = tmp_path_factory.mktemp("spline") / "spline.script"
    path.write_text(render(prog)[0])
    return path


def _log_run(run, tmp_path: Path, script: Path, rig: Path) -> Path:
    log = tmp_path / "run.csv"
    with spawn_emulator("--speed", "20", "--rig", str(rig)) as ep:
        rc, out, err = run(ep.upload_args(script, "--target", str(rig), "--log", str(log)))
    assert rc == 0, err
    return log


@pytest.mark.parametrize("ticks", [3, 0])
def test_the_dead_time_of_the_emulator_is_recovered_from_its_log(run, tmp_path, spline_script, ticks):
    rig = _rig_with_dead_time(tmp_path, ticks)
    log = _log_run(run, tmp_path, spline_script, rig)
    with open(log, newline="") as f:
        head = next(csv.reader(f))
    assert tuple(head) == contract.LOG_COLUMNS and "target_qd_5" in head
    fitted = tmp_path / "fitted.yaml"
    rc, out, err = run(["rig", "fit-motion", str(log), "-o", str(fitted), "--report", str(tmp_path / "fit.json")])
    assert rc == 0, err
    assert f"dead time: {ticks} ticks" in out
    assert load_rig(fitted).speedj_dead_time_ticks == ticks
    assert SpeedControlModel.of_rig(load_rig(fitted)).dead_time_ticks == ticks
    fit = fit_motion(read_motion_log(log), 0.002)
    assert fit.dead_time_ticks == ticks
    assert fit.dead_time_s == pytest.approx(ticks * 0.002, abs=1e-4)
    # the log's 6 decimals are the only error left: the model is the emulator's
    assert fit.residual_rms_rad < 2e-6 and fit.residual_max_rad < 5e-6
    assert fit.lag_s < 1e-4 and fit.ramp_residual_rms_rad < 2e-6 and fit.qd_residual_rms_rad_s < 2e-5
    assert fit.fitted_rows > 1000
    if ticks != SpeedControlModel().dead_time_ticks:  # the default explains it worse, by far
        assert fit.default_residual_rms_rad > max(1e-4, 100 * fit.residual_rms_rad)


def test_a_refit_replaces_the_section_and_keeps_the_rest(run, tmp_path, spline_script):
    log = _log_run(run, tmp_path, spline_script, _rig_with_dead_time(tmp_path, 3))
    fit = fit_motion(read_motion_log(log), 0.002)
    base = default_target().read_text()
    once = controller_rig_text(base, fit)
    twice = controller_rig_text(once, fit)
    assert once == twice and once.count("controller:") == 1
    assert once.index("controller:") < once.index("\ncello:")
    stripped = once.replace(once[once.index("# --- the controller model"):once.index("# --- fitted geometry")], "")
    assert stripped.replace("\n", "") == base.replace("\n", "")


def test_a_log_without_the_motion_columns_is_refused_in_one_line(run, tmp_path):
    log = tmp_path / "old.csv"
    cols = [c for c in contract.LOG_COLUMNS if not c.startswith(("target_q", "target_qd"))]
    log.write_text(",".join(cols) + "\n" + ",".join("0" for _ in cols) + "\n")
    rc, out, err = run(["rig", "fit-motion", str(log)])
    assert rc == 2 and out == ""
    assert err.count("\n") == 1
    assert "the log has no target_q_0..5, target_qd_0..5 columns" in err and "cellocc upload" in err and "--log" in err


def test_a_log_with_empty_target_columns_names_them(run, tmp_path):
    log = tmp_path / "empty.csv"
    row = {c: ("" if c.startswith("target_qd") else "0.1") for c in contract.LOG_COLUMNS}
    with open(log, "w", newline="") as f:
        w = csv.DictWriter(f, contract.LOG_COLUMNS)
        w.writeheader()
        for i in range(100):
            w.writerow({**row, "timestamp_robot": f"{i * 0.002:.6f}"})
    rc, out, err = run(["rig", "fit-motion", str(log)])
    assert rc == 2 and err.count("\n") == 1
    assert "target_qd_0..5 columns are empty" in err and "recompile" in err


def test_a_log_that_never_moves_is_refused(run, tmp_path):
    log = tmp_path / "still.csv"
    with open(log, "w", newline="") as f:
        w = csv.DictWriter(f, contract.LOG_COLUMNS)
        w.writeheader()
        for i in range(200):
            w.writerow({c: "0.0" if c.startswith("target_qd") else "0.5" for c in contract.LOG_COLUMNS}
                       | {"timestamp_robot": f"{i * 0.002:.6f}"})
    rc, _, err = run(["rig", "fit-motion", str(log)])
    assert rc == 2 and "nothing to fit" in err


@pytest.mark.skipif(not DEFAULT_REFERENCE.is_dir(), reason="../shared/reference (the real robot's logs) is absent")
def test_the_real_reference_logs_cannot_be_fitted_and_say_why(run):
    """The reference rig's logs (125 Hz, movel/movej) carry q_* and some qd_*, but no target: no fit."""
    for log in sorted(DEFAULT_REFERENCE.glob("*-ur5e-rtde.csv")):
        rc, out, err = run(["rig", "fit-motion", str(log)])
        assert rc == 2 and err.count("\n") == 1, err
        assert "target_q_0..5" in err and "actual_q_0..5" in err and "cellocc upload" in err


def test_the_rig_section_is_checked():
    import yaml

    from compiler.rig import rig_from_dict

    data = yaml.safe_load(default_target().read_text())
    assert rig_from_dict(data).speedj_dead_time_ticks is None
    assert SpeedControlModel.of_rig(rig_from_dict(data)) == SpeedControlModel()
    for bad in (-1, 101, 2.5, "two"):
        with pytest.raises(RigError, match="controller.speedj_dead_time_ticks"):
            rig_from_dict({**data, "controller": {"speedj_dead_time_ticks": bad}})
    with pytest.raises(RigError, match="controller"):
        rig_from_dict({**data, "controller": {"dead_time": 3}})


def test_the_fit_tracks_a_lag_the_model_lacks():
    """A synthetic log: the arm 3 ticks late, then lagging 10 ms; the fit names the lag and warns."""
    from scipy.signal import lfilter

    from compiler.sim.motion_fit import MotionLog

    n, p = 3000, 0.002
    t = np.arange(n) * p
    target = np.stack([0.3 * np.sin(2 * np.pi * (0.7 + 0.2 * j) * t) for j in range(6)], axis=1)
    target_qd = np.gradient(target, p, axis=0)
    a = 1 - np.exp(-p / 0.010)
    late = np.vstack([np.repeat(target[:1], 3, axis=0), target[:-3]])
    actual, _ = lfilter([a], [1, a - 1], late, axis=0, zi=(1 - a) * late[:1])
    fit = fit_motion(MotionLog("synthetic.csv", p, t, target, actual, target_qd, np.gradient(actual, p, axis=0),
                               None, n), p)
    assert fit.lag_s == pytest.approx(0.010, rel=0.05) and fit.lag_delay_s == pytest.approx(0.006, abs=1e-9)
    assert fit.lag_residual_rms_rad < 1e-3 * fit.residual_rms_rad
    assert any("lacks it" in line for line in fit.lines())


def test_a_log_row_carries_the_motion_under_rtde_names():
    from compiler.backend.header import parse_header
    from compiler.robot.run_log import Labeller, Sample

    from robot.handmade import handmade_script

    labeller = Labeller(parse_header(handmade_script([("D", 0.3)])))
    q, qd, tq, tqd = (0.1,) * 6, (0.2,) * 6, (0.3,) * 6, (0.4,) * 6
    with_target = Sample(10.0, q, qd, (0.0,) * 6, (0.0,) * 6, 2, 1, 1.0, 0, 3, tq, tqd)
    row = dict(zip(contract.LOG_COLUMNS, labeller.row(with_target, 9.0, 9.5)))
    for field, v in (("target_q", "0.3"), ("actual_q", "0.1"), ("target_qd", "0.4"), ("actual_qd", "0.2")):
        assert [row[f"{field}_{j}"] for j in range(6)] == [v + "00000"] * 6
    assert row["q_base"] == row["actual_q_0"] and row["qd_wrist3"] == row["actual_qd_5"]
    old = dict(zip(contract.LOG_COLUMNS, labeller.row(Sample(10.0, q, qd, (0.0,) * 6, (0.0,) * 6, 2, 1, 1.0, 0, 3),
                                                       9.0, 9.5)))
    assert all(old[f"target_q{d}_{j}"] == "" for d in ("", "d") for j in range(6)) and old["actual_q_0"] == "0.100000"


def test_the_recipe_and_the_emulator_carry_the_motion_fields():
    from compiler.robot.emulator import OUTPUTS

    assert set(contract.MOTION_FIELDS) <= set(contract.RTDE_FIELDS)
    assert set(contract.RTDE_FIELDS) <= set(OUTPUTS)


def test_verify_replays_with_the_rigs_dead_time(tmp_path, spline_script):
    """verify's replay (as batch logs it) of the spline on a rig with 4 ticks fits back to 4; the emulator's
    engine takes the rig's model too."""
    from compiler.backend.header import parse_header
    from compiler.batch.replay_log import ReplayLog
    from compiler.robot.engine import UrscriptEngineFactory
    from compiler.sim.verify import Verifier

    rig = load_rig(_rig_with_dead_time(tmp_path, 4))
    text = spline_script.read_text()
    assert UrscriptEngineFactory(rig).load(text, rig.safe_joints_rad).speed_model.dead_time_ticks == 4
    verifier = Verifier(rig.raw, rig.path)
    log = tmp_path / "replay.csv"
    with open(log, "w", newline="") as f:
        sink = ReplayLog(parse_header(text), 0.002, f, UR5eModel.from_rig(rig.tool.tcp_pose, rig.tool.payload_kg,
                                                                          rig.tool.payload_cog_m))
        verifier.verify(text, str(spline_script), [sink])
    fit = fit_motion(read_motion_log(log), 0.002)
    assert fit.dead_time_ticks == 4 and fit.residual_rms_rad < 2e-6


def test_an_older_scripts_log_warns_and_is_refused_by_the_fit(run, tmp_path):
    """A header whose recipe predates target_qd: upload warns, logs the column empty; the fit names it."""
    from compiler.backend.header import seal

    from robot.handmade import handmade_script

    new = ",".join(contract.RTDE_FIELDS)
    old = ",".join(f for f in contract.RTDE_FIELDS if f != "target_qd")
    script = tmp_path / "old.script"
    script.write_text(seal(handmade_script([("D", 0.3), ("A", 0.4)]).replace(new, old)))
    log = tmp_path / "old.csv"
    with spawn_emulator("--speed", "20") as ep:
        rc, out, err = run(ep.upload_args(script, "--log", str(log)))
    assert rc == 0, err
    assert "lack target_qd: the log's target_qd columns stay empty" in err
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    assert all(r["target_qd_0"] == "" for r in rows) and rows[-1]["target_q_0"] != ""
    rc, out, err = run(["rig", "fit-motion", str(log)])
    assert rc == 2 and err.count("\n") == 1 and "target_qd_0..5 columns are empty" in err


def test_a_script_cut_after_an_open_call_is_a_syntax_error():
    """The header grew by `target_qd`, and tests/sim's 9,000-character cut then ends in `sleep(`: the
    parser read past its last token (an IndexError, verify's exit 3) instead of naming the place."""
    from compiler.sim.urscript import URScriptSyntaxError, parse_program

    with pytest.raises(URScriptSyntaxError, match="end of file"):
        parse_program("def p():\n  sleep(", "cut.script")
