"""Follow a program's run over RTDE: detect its start and end, log it, measure its onsets."""
from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

from compiler import contract
from compiler.backend.header import ScriptHeader
from compiler.errors import format_beat
from compiler.robot import rtde_protocol as rp
from compiler.robot.onsets import OnsetSummary, OnsetTracker
from compiler.robot.rtde_client import DataPackage, RTDEClient
from compiler.robot.net import ConnectionLost
from compiler.robot.run_log import SAFETY_NORMAL, CsvLog, Labeller, Sample, register_fields

# Controller time logged after the program ends, so the log shows the arm at rest.
TAIL_S = 0.1
# Controller time allowed between sending the program and its first frame.
START_TIMEOUT_S = 10.0


class Ending(enum.Enum):
    COMPLETED = "completed"  # the program-end flag written, program stopped by itself
    STOPPED = "stopped"  # program stopped before its end (dashboard stop, runtime error)
    PROTECTIVE_STOP = "protective_stop"
    NOT_STARTED = "not_started"  # refused or never began (compile error, local control)
    CONNECTION_LOST = "connection_lost"
    TIMEOUT = "timeout"
    INTERRUPTED = "interrupted"  # Ctrl-C; the program was stopped from the dashboard

    @property
    def ok(self) -> bool:
        return self is Ending.COMPLETED


@dataclass(frozen=True, slots=True)
class RunResult:
    ended: Ending
    message: str
    rows: int  # RTDE samples received (= CSV rows when logging)
    dropped_packets: int
    speed_scaling_min: float | None
    onsets: OnsetSummary

    def report(self) -> dict:
        return {
            "notes": [o.to_json() for o in self.onsets.onsets],
            "max_onset_error_s": _round(self.onsets.max_abs_error_s),
            "median_onset_error_s": _round(self.onsets.median_abs_error_s),
            "rows": self.rows,
            "dropped_packets": self.dropped_packets,
            "speed_scaling_min": self.speed_scaling_min,
            "ended": self.ended.value,
            "message": self.message,
        }


def _round(v: float | None) -> float | None:
    return None if v is None else round(v, 6)


class RunFollower:
    """State of one followed run, fed sample by sample (robot clock only)."""

    def __init__(self, header: ScriptHeader, log: CsvLog | None, warn: Callable[[str], None],
                 run_timeout_s: float | None = None):
        self.header = header
        self.log = log
        self.warn = warn
        self.labeller = Labeller(header)
        self.tracker = OnsetTracker(header)
        self.note_field, self.event_field = register_fields(header)
        self.period_s = 1.0 / header.rtde_frequency_hz
        # Generous: the arm may run slower than planned (speed scaling), never faster.
        planned_s = float(header.fields.get("program-duration-s", header.duration_s))
        self.run_timeout_s = run_timeout_s if run_timeout_s is not None else 2.0 * planned_s + 60.0
        self.first_ts: float | None = None
        self.last_ts: float | None = None
        self.sent_after_ts: float | None = None  # last timestamp seen before the program was sent
        self.t0: float | None = None
        self.ended: Ending | None = None
        self.message = ""
        self._end_ts: float | None = None
        self._last_error = ""
        self._last: Sample | None = None
        self._scaled = False
        self.samples = 0
        self.dropped_packets = 0
        self.speed_scaling_min: float | None = None
        self._pending: list[tuple[Sample, float, float | None]] = []  # logged at flush, all at once

    @property
    def done(self) -> bool:
        return self.ended is not None and (self._end_ts is None or (self.last_ts or 0.0) >= self._end_ts + TAIL_S)

    def mark_sent(self) -> None:
        self.sent_after_ts = self.last_ts if self.last_ts is not None else float("-inf")

    def on_text(self, msg: rp.TextMessage) -> None:
        if msg.level <= rp.MessageLevel.WARNING and self.sent:  # e.g. what replaced the program
            self._last_error = f"{msg.source}: {msg.message}"
        if msg.level <= rp.MessageLevel.ERROR:
            if self.t0 is None and self.sent_after_ts is not None and self.ended is None:
                self._finish(Ending.NOT_STARTED, f"the controller refused the program: {self._last_error}", None)

    def on_sample(self, values: dict[str, object]) -> None:
        s = Sample.from_values(values, self.note_field, self.event_field)
        self.samples += 1
        if self.first_ts is None:
            self.first_ts = s.timestamp_s
        if self.last_ts is not None:
            gap = s.timestamp_s - self.last_ts
            if gap > 1.5 * self.period_s:
                self.dropped_packets += round(gap / self.period_s) - 1
        self.last_ts = s.timestamp_s
        if self.ended is None:
            self._advance(s)
        if self.t0 is not None and s.timestamp_s >= self.t0:
            self.tracker.observe(s.timestamp_s, s.note_index, s.event_code)
            self.speed_scaling_min = s.speed_scaling if self.speed_scaling_min is None else min(self.speed_scaling_min, s.speed_scaling)
        if self.log is not None:
            self._pending.append((s, self.first_ts, self.t0))
        self._last = s

    def flush(self) -> None:
        if self.log is not None and self._pending:
            self.log.write(self.labeller.lines_of(self._pending))
            self._pending = []

    def lose(self, why: str) -> None:
        self._finish(Ending.CONNECTION_LOST, f"{why} {self._where_now()}".strip(), None)

    def interrupt(self, what_was_done: str) -> None:
        self._finish(Ending.INTERRUPTED, f"interrupted {self._where_now()}; {what_was_done}", None)

    @property
    def sent(self) -> bool:
        return self.sent_after_ts is not None

    def result(self) -> RunResult:
        self.flush()
        return RunResult(self.ended or Ending.CONNECTION_LOST, self.message, self.samples,
                         self.dropped_packets, self.speed_scaling_min, OnsetSummary.of(self.tracker.onsets(self.t0)))

    def _advance(self, s: Sample) -> None:
        if self.t0 is None:
            after_send = self.sent_after_ts is not None and s.timestamp_s > self.sent_after_ts
            was_playing = self._last is not None and self._last.playing
            # A program protective-stopped in its first frame is never seen PLAYING: it started and stopped.
            if after_send and (s.playing or s.safety_mode != SAFETY_NORMAL) and not was_playing:
                self.t0 = s.timestamp_s
            elif after_send and s.timestamp_s - self.sent_after_ts > START_TIMEOUT_S:  # type: ignore[operator]
                self._finish(Ending.NOT_STARTED, f"the program did not start within {START_TIMEOUT_S:g} s "
                             f"(controller time) of the upload{self._error_suffix()}", None)
            if self.t0 is None:
                return
        if s.speed_scaling < 1.0 and not self._scaled:
            self.warn(f"speed scaling dropped to {s.speed_scaling:.2f} {self._where(s)}")
        self._scaled = s.speed_scaling < 1.0
        if s.safety_mode != SAFETY_NORMAL:
            self._finish(Ending.PROTECTIVE_STOP, f"protective stop (safety mode {s.safety_mode}) {self._where(s)}"
                         f"{self._error_suffix()}", s)
        elif not s.playing:
            if s.event_code == contract.PROGRAM_END.code:
                self._finish(Ending.COMPLETED, f"completed in {s.timestamp_s - self.t0:.3f} s", s)
            else:
                self._finish(Ending.STOPPED, f"program stopped before its end {self._where(s)}{self._error_suffix()}", s)
        elif s.timestamp_s - self.t0 > self.run_timeout_s:
            self._finish(Ending.TIMEOUT, f"still running after {self.run_timeout_s:g} s {self._where(s)}", None)

    def _finish(self, ending: Ending, message: str, at: Sample | None) -> None:
        self.ended, self.message = ending, message
        self._end_ts = None if at is None else at.timestamp_s

    def _error_suffix(self) -> str:
        return f" (last controller message: {self._last_error})" if self._last_error else ""

    def _where_now(self) -> str:
        return self._where(self._last) if self._last is not None and self.t0 is not None else "before the program started"

    def _where(self, s: Sample) -> str:
        t = s.timestamp_s - (self.t0 or s.timestamp_s)
        note = self.labeller.note(s.note_index)
        if note is None:
            return f"at program time {t:.3f} s (no note sounding)"
        where = "during the crossing to" if self.labeller.event_type(s.event_code) == "Transition" else "at"
        return (f"{where} note {note.index} {note.name} on {note.string} (bar {note.bar} beat {format_beat(note.beat)}), "
                f"program time {t:.3f} s")


def follow(client: RTDEClient, follower: RunFollower, send: Callable[[], None], should_stop: Callable[[], bool]) -> None:
    """Stream samples into `follower`, calling `send()` once the stream is live.

    Returns when the run is over, the connection is lost, or `should_stop()` (checked between batches).
    """
    sent = False
    try:
        while not follower.done and not should_stop():
            for msg in client.receive():
                if isinstance(msg, DataPackage):
                    follower.on_sample(msg.values)
                else:
                    follower.on_text(msg)
            follower.flush()
            if not sent:
                follower.mark_sent()
                send()
                sent = True
    except ConnectionLost as exc:
        follower.lose(exc.message)
    finally:
        follower.flush()
