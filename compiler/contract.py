"""The script's contract: event codes, registers, header, RTDE recipe and run-log columns, in one table.

Lowering writes these codes, the backend the registers, header lines and recipe, the header parser
checks a script against them, and verify, the run follower and the logger read them back; nothing
else spells a code. Flags 1-8 and 101-120, their labels and the log's first columns are the research
group's (docs/script-format.md): tools written for the paper's dataset read cellocc's logs unchanged.
Imports nothing heavy: only the IR's String.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

from compiler.ir.common import String

HEADER_VERSION = 1


class EventKind(enum.StrEnum):
    """What an event flag announces."""

    IDLE = "idle"
    NOTE = "note"
    CROSSING = "crossing"
    REST = "rest"
    REST_LIFTED = "rest_lifted"
    BOW_CHANGE = "bow_change"
    RETAKE = "retake"
    APPROACH = "approach"
    RETREAT = "retreat"
    PROGRAM_END = "program_end"


@dataclass(frozen=True, slots=True)
class Event:
    """One value of the event register. `label` is the group's logger's (`START a_bow`, `END d_to_a`)."""

    code: int
    kind: EventKind
    end: bool  # an END flag (the start's code + 1); False for a START or a single event
    label: str
    strings: tuple[String, ...] = ()  # a note's string, or a crossing's (from, to)
    log_type: str = ""  # the run log's current_event_type

    @property
    def paper(self) -> bool:
        """One of the released logs' flags (notes 1-8, crossings 101-124)."""
        return self.kind in (EventKind.NOTE, EventKind.CROSSING)


# The group's logger (shared/README, "The paper's data conventions"): a START flag and END = START + 1.
NOTE_START_CODE = {String.A: 1, String.D: 3, String.G: 5, String.C: 7}
# 101-120 as released; A<->C never occurs in their logs, and takes 121-124, the next free pairs.
CROSSING_START_CODE = {
    (String.A, String.D): 101, (String.D, String.A): 103, (String.D, String.G): 105, (String.G, String.D): 107,
    (String.A, String.G): 109, (String.G, String.A): 111, (String.D, String.C): 113, (String.C, String.D): 115,
    (String.G, String.C): 117, (String.C, String.G): 119, (String.A, String.C): 121, (String.C, String.A): 123,
}
END_OFFSET = 1


def _s(x: String) -> str:
    return x.value.lower()


def _table() -> tuple[Event, ...]:
    rows = [Event(0, EventKind.IDLE, False, "idle", log_type="Idle")]
    for s, c in NOTE_START_CODE.items():
        rows += [Event(c, EventKind.NOTE, False, f"START {_s(s)}_bow", (s,), "Note"),
                 Event(c + END_OFFSET, EventKind.NOTE, True, f"END {_s(s)}_bow", (s,), "Note")]
    for (a, b), c in CROSSING_START_CODE.items():
        rows += [Event(c, EventKind.CROSSING, False, f"START {_s(a)}_to_{_s(b)}", (a, b), "Transition"),
                 Event(c + END_OFFSET, EventKind.CROSSING, True, f"END {_s(a)}_to_{_s(b)}", (a, b), "Transition")]
    # cellocc's own, outside the paper's ranges (0, 1-8, 101-124); a single flag each
    rows += [
        Event(201, EventKind.REST, False, "START rest", log_type="Rest"),
        Event(203, EventKind.REST_LIFTED, False, "START rest_lifted", log_type="Rest"),
        Event(205, EventKind.BOW_CHANGE, False, "START bow_change", log_type="Note"),
        Event(207, EventKind.RETAKE, False, "START retake", log_type="Retake"),
        Event(301, EventKind.APPROACH, False, "START approach", log_type="Approach"),
        Event(303, EventKind.RETREAT, False, "START retreat", log_type="Retreat"),
        Event(399, EventKind.PROGRAM_END, False, "END program", log_type="End"),
    ]
    return tuple(sorted(rows, key=lambda e: e.code))


EVENTS: tuple[Event, ...] = _table()
BY_CODE: dict[int, Event] = {e.code: e for e in EVENTS}
_SINGLE = {e.kind: e for e in EVENTS if not e.paper}
IDLE, REST, REST_LIFTED, BOW_CHANGE, RETAKE, APPROACH, RETREAT, PROGRAM_END = (
    _SINGLE[k] for k in (EventKind.IDLE, EventKind.REST, EventKind.REST_LIFTED, EventKind.BOW_CHANGE,
                         EventKind.RETAKE, EventKind.APPROACH, EventKind.RETREAT, EventKind.PROGRAM_END))


NOTE_START_CODES = frozenset(e.code for e in EVENTS if e.kind is EventKind.NOTE and not e.end)


def note_event(s: String, end: bool = False) -> Event:
    return BY_CODE[NOTE_START_CODE[s] + (END_OFFSET if end else 0)]


def crossing_event(a: String, b: String, end: bool = False) -> Event:
    return BY_CODE[CROSSING_START_CODE[(a, b)] + (END_OFFSET if end else 0)]


def header_line(e: Event) -> str:
    """The value of the script header's `# event:` line for e."""
    return f"{e.code} {e.label}"


# -- registers and RTDE recipe -------------------------------------------------------------------
REGISTER_NOTE_INDEX = 24  # UR reserves output registers 24-47 for external RTDE clients
REGISTER_EVENT = 25
NO_NOTE = -1  # the note-index register outside the notes (approach, retreat)
RTDE_FREQUENCY_HZ = 500
MAX_RTDE_FREQUENCY_HZ = 500


def register_field(register: int) -> str:
    return f"output_int_register_{register}"


# What the run follower and the logger read, besides the two registers.
FOLLOW_FIELDS = ("timestamp", "actual_q", "actual_qd", "actual_TCP_pose", "actual_TCP_force", "runtime_state",
                 "safety_mode", "speed_scaling")
RTDE_FIELDS = ("timestamp", "target_q", "actual_q", "actual_qd", "actual_TCP_pose", "actual_TCP_speed",
               "actual_TCP_force", "runtime_state", "robot_mode", "safety_mode", "speed_scaling",
               register_field(REGISTER_NOTE_INDEX), register_field(REGISTER_EVENT))

# -- header --------------------------------------------------------------------------------------
NOTE_COLUMNS = ("index", "pitch", "name", "string", "bowing", "onset_s", "duration_s", "bar", "beat",
                "planned_onset_s", "dynamic", "slur", "articulation", "bow_speed_m_s", "force_n", "sounding_point_m")
# Scripts before the dynamics columns end at planned_onset_s (or before it): still read.
NOTE_COLUMNS_BEFORE_DYNAMICS = 10
REQUIRED_HEADER_KEYS = ("rtde-frequency-hz", "rtde-fields", "register-note-index", "register-event",
                        "duration-s", "program-start-s")

# -- run log (`upload --log`) --------------------------------------------------------------------
JOINT_NAMES = ("base", "shoulder", "elbow", "wrist1", "wrist2", "wrist3")
POSE_NAMES = ("x", "y", "z", "rx", "ry", "rz")
# The fields of the paper's released URSim dataset, in order (shared/README, "The paper's data
# conventions"); `current_note_number` is the MIDI pitch, `current_note_name` like `D4`.
PAPER_COLUMNS = (
    "timestamp_robot", "time_elapsed_sec", "event_flag", "event_label", "current_event_type",
    "current_note_number", "current_note_name", "current_string", "current_bowing", "remaining_duration_sec",
    "TCP_pose_x", "TCP_pose_y", "TCP_pose_z", "TCP_pose_rx", "TCP_pose_ry", "TCP_pose_rz",
    "q_base", "q_shoulder", "q_elbow", "q_wrist1", "q_wrist2", "q_wrist3",
)
# As the group's real-robot logs carry them after q_wrist3: RTDE actual_TCP_force [N, N m].
FORCE_COLUMNS = tuple(f"TCP_force_{p}" for p in POSE_NAMES)
EXTRA_COLUMNS = (*(f"qd_{j}" for j in JOINT_NAMES), "note_index", "speed_scaling")
LOG_COLUMNS = PAPER_COLUMNS + FORCE_COLUMNS + EXTRA_COLUMNS
