"""`cellocc upload`: check a script, show it, confirm, send it, follow and log the run."""
from __future__ import annotations

import json
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from compiler.backend.header import ScriptHeader
from compiler.errors import CelloccError, RobotError, ScriptError
from compiler.fsutil import write_atomic
from compiler.resources import default_target
from compiler.rig import load_rig
from compiler.robot.dashboard import DashboardClient
from compiler.robot.follow import Ending, RunFollower, RunResult, follow
from compiler.robot.net import is_loopback
from compiler.robot.pendant import SftpLogin, copy_to_pendant
from compiler.robot.recheck import Recheck, recheck_script
from compiler.robot.rtde_client import DataPackage, RTDEClient
from compiler.robot.run_log import CsvLog, check_recipe, missing_motion_fields
from compiler.robot.script_check import CheckedScript, check_script, describe
from compiler.robot.secondary import send_program


# Farther than this [rad] on any joint from the rig's safe joints, the script is re-checked from where the arm is.
START_POSE_TOLERANCE_RAD = 1e-3


@dataclass(frozen=True, slots=True)
class Robot:
    """Where the controller's services are; every socket uses `timeout_s`."""

    host: str
    secondary_port: int
    rtde_port: int
    dashboard_port: int
    timeout_s: float


def run_upload(args) -> int:
    return upload(args, sys.stdin, sys.stdout, sys.stderr)


def upload(args, stdin: TextIO, stdout: TextIO, stderr: TextIO, *,
           recheck: Callable[..., Recheck | None] = recheck_script) -> int:
    """`recheck(script, rig, path[, q_start_rad])` is replaceable in-process only, for tests that must get
    a violating script to the emulator."""
    path = str(args.script)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ScriptError(f"cannot read the script: {exc.strerror}", path=path) from None
    script = check_script(data, path, args.force)
    rig = load_rig(args.target or default_target())
    _print_recheck(recheck(script, rig, path), "", stdout)  # --force or not
    for out in (args.report, args.log):  # refuse before the arm moves, not after
        if out and (Path(out).is_dir() or not Path(out).resolve().parent.is_dir()):
            raise CelloccError("cannot write there (a folder, or its folder does not exist)", path=out)
    if args.to_pendant:
        return _to_pendant(args, script, data, stdout, stderr)
    if script.header is None and (args.log or not args.no_wait):
        raise ScriptError("a script without a cellocc header cannot be followed or logged; add --no-wait", path=path)
    if script.header is not None:
        check_recipe(script.header, path)
        missing = missing_motion_fields(script.header)
        if args.log and missing:
            print(f"warning: {path}: the header's rtde-fields lack {', '.join(missing)}: the log's "
                  f"{'/'.join(missing)} columns stay empty and `cellocc rig fit-motion` cannot use it "
                  "(recompile the score)", file=stderr)
    robot = Robot(args.host, args.port, args.rtde_port, args.dashboard_port, args.connect_timeout_s)
    for line in describe(script):
        print(line, file=stdout)
    if not args.yes and not is_loopback(robot.host) and not _confirm(robot.host, stdin, stdout):
        print("not sent", file=stdout)
        return 1
    try:
        with DashboardClient(robot.host, robot.dashboard_port, robot.timeout_s) as dashboard:
            _check_ready(dashboard)
        q_arm = _arm_joints(robot)
        if float(np.max(np.abs(q_arm - rig.safe_joints_rad))) > START_POSE_TOLERANCE_RAD:
            # the program's first move starts where the arm is, not where the re-check assumed
            _print_recheck(recheck(script, rig, path, q_arm), " again from the arm's joints", stdout)
        if args.no_wait or script.header is None:  # a header-less script is only accepted with --no-wait
            send_program(robot.host, script.text, robot.secondary_port, robot.timeout_s)
            print(f"sent {script.name} to {robot.host}; not following the run (--no-wait)", file=stdout)
            return 0
        result = _follow_run(robot, script, script.header, args, stderr)
    except RobotError as exc:
        print(f"cellocc: upload: {exc.one_line()}", file=stderr)
        return 1
    _print_result(result, args, stdout, stderr)
    if args.report:
        try:
            write_atomic(args.report, json.dumps(result.report(), indent=2) + "\n")
        except CelloccError as exc:
            print(f"cellocc: upload: {exc.one_line()}", file=stderr)
            return 1
    return 0 if result.ended.ok else 1


def _print_recheck(checked: Recheck | None, how: str, stdout: TextIO) -> None:
    if checked is not None:
        print(f"re-checked{how}: {checked.notes} notes, {checked.program_s:.2f} s of program time against the "
              f"rig's limits and the note table, in {checked.elapsed_s:.2f} s", file=stdout)


def _arm_joints(robot: Robot) -> np.ndarray:
    """The arm's joints now (one RTDE sample) [rad], (6,)."""
    with RTDEClient(robot.host, robot.rtde_port, robot.timeout_s) as client:
        client.setup_outputs(("actual_q",), 10.0)
        client.start()
        while True:
            for m in client.receive():
                if isinstance(m, DataPackage):
                    return np.array(m.values["actual_q"], dtype=float)


def _confirm(host: str, stdin: TextIO, stdout: TextIO) -> bool:
    print(f"The arm at {host} will move. Type 'yes' to run it: ", end="", file=stdout, flush=True)
    answer = stdin.readline()
    return answer.strip().lower() == "yes"


def _check_ready(dashboard: DashboardClient) -> None:
    remote = dashboard.command("is in remote control")
    if remote != "true":
        raise RobotError(f"the robot is not in remote control (dashboard said {remote!r}): "
                         "switch it to Remote Control on the teach pendant")
    safety = dashboard.command("safetystatus")
    if safety.split(":")[-1].strip() not in ("NORMAL", "REDUCED"):
        raise RobotError(f"the robot is not ready: {safety}")
    # The run is recognised by runtime_state switching to PLAYING; another program running would hide that.
    if dashboard.command("running") == "Program running: true":
        raise RobotError(f"a program is running ({dashboard.command('programState')}); stop it first")


def _follow_run(robot: Robot, script: CheckedScript, header: ScriptHeader, args, stderr: TextIO) -> RunResult:
    with _log_file(args.log) as stream:
        log = CsvLog(stream) if stream is not None else None
        follower = RunFollower(header, log, lambda m: print(f"warning: {m}", file=stderr, flush=True), args.timeout_s)
        with RTDEClient(robot.host, robot.rtde_port, robot.timeout_s) as client:
            client.setup_outputs(header.rtde_fields, header.rtde_frequency_hz)
            client.start()
            with _interrupt_flag() as interrupted:
                follow(client, follower, lambda: send_program(robot.host, script.text, robot.secondary_port, robot.timeout_s),
                       interrupted.is_set)
            if interrupted.is_set() and follower.sent:
                # A fresh connection: a dashboard idle for the whole run may have been dropped.
                with DashboardClient(robot.host, robot.dashboard_port, robot.timeout_s) as dashboard:
                    reply = dashboard.command("stop")
                follower.interrupt("dashboard stop sent")
                print(f"interrupted: sent dashboard stop ({reply})", file=stderr)
            elif interrupted.is_set():
                follower.interrupt("the program was not sent")
        result = follower.result()
        if follower.sent and result.ended in (Ending.TIMEOUT, Ending.CONNECTION_LOST):
            # we stop following: do not leave the arm moving unobserved
            try:
                with DashboardClient(robot.host, robot.dashboard_port, robot.timeout_s) as dashboard:
                    reply = dashboard.command("stop")
                print(f"{result.ended.value}: sent dashboard stop ({reply})", file=stderr)
            except (RobotError, OSError) as exc:
                print(f"{result.ended.value}: could not stop the program ({exc}); the arm may still be "
                      "moving: stop it on the teach pendant", file=stderr)
        return result


@contextmanager
def _log_file(path: str | None) -> Iterator[TextIO | None]:
    if path is None:
        yield None
        return
    try:
        stream = open(path, "w", encoding="ascii", newline="")
    except OSError as exc:
        raise CelloccError(f"cannot write the log: {exc.strerror}", path=path) from None
    with stream:
        yield stream


@contextmanager
def _interrupt_flag() -> Iterator[threading.Event]:
    """Ctrl-C sets a flag the follow loop checks between batches, so no row is cut in half."""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    previous = signal.signal(signal.SIGINT, lambda *_: flag.set())
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)


def _print_result(result: RunResult, args, stdout: TextIO, stderr: TextIO) -> None:
    out = stdout if result.ended.ok else stderr
    print(f"run {result.ended.value}: {result.message}", file=out)
    if args.log:
        print(f"log: {result.rows} rows in {args.log}, {result.dropped_packets} dropped packets", file=stdout)
    if result.speed_scaling_min is not None and result.speed_scaling_min < 1.0:
        print(f"speed scaling fell to {result.speed_scaling_min:.2f}", file=stdout)
    if result.ended is not Ending.NOT_STARTED:
        for line in result.onsets.describe(args.late_ms / 1000.0):
            print(line, file=stdout)


def _to_pendant(args, script: CheckedScript, data: bytes, stdout: TextIO, stderr: TextIO) -> int:
    user = args.sftp_user or os.environ.get("CELLOCC_SFTP_USER")
    password = args.sftp_password if args.sftp_password is not None else os.environ.get("CELLOCC_SFTP_PASSWORD")
    if not user or password is None:
        raise RobotError("--to-pendant needs a login: --sftp-user/--sftp-password or CELLOCC_SFTP_USER/CELLOCC_SFTP_PASSWORD")
    stem = Path(args.script).stem
    files = {f"{stem}.script": data, f"{stem}.txt": _readme(script).encode("ascii", "replace")}
    try:
        written = copy_to_pendant(args.host, SftpLogin(user, password), files, args.dir, args.sftp_port, args.connect_timeout_s)
    except RobotError as exc:
        print(f"cellocc: upload: {exc.one_line()}", file=stderr)
        return 1
    for remote in written:
        print(f"copied {remote}", file=stdout)
    return 0


def _readme(script: CheckedScript) -> str:
    lines = [f"{script.name}: written by cellocc; load it in a Script node (File) on the teach pendant."]
    lines += describe(script)
    if script.header is not None:
        lines.append("notes: index name string bowing onset_s duration_s bar:beat")
        lines += [f"  {n.index} {n.name} {n.string} {n.bowing} {n.onset_s:.3f} {n.duration_s:.3f} {n.bar}:{n.beat:g}"
                  for n in script.header.notes]
    return "\n".join(lines) + "\n"

