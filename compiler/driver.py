"""The compile pipeline: MIDI -> score -> performance -> motion -> URScript.

The driver runs the passes in order, verifies the IR after each one, can
dump it after any pass, and times them. It raises CelloccError on bad input
and returns diagnostics as data; it never chooses an exit status.
"""
from __future__ import annotations

import gc
import statistics
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from compiler import __version__, bowing_search, contract
from compiler.backend import urscript
from compiler.checks import MotionCheck, check_motion
from compiler.choices import CROSSING_CHOICES, MOTION_CHOICES, PASS_NAMES, PROFILES
from compiler.errors import CelloccError, Diagnostic, Level, TimingError
from compiler.frontend.bowings import load_bowings
from compiler.ir.common import note_name
from compiler.ir.dump import dump
from compiler.ir.motion import MotionProgram
from compiler.ir.performance import Performance, TransitionKind
from compiler.kinematics.ur5e import MANIPULABILITY_MIN_M3
from compiler.options import CompileOptions
from compiler.passes.bowing import searches
from compiler.passes.lowering import Lower, RollsTooFast, stroke_places
from compiler.passes.base import Observer, run_pass
from compiler.passes.timing import REPORT_THRESHOLD_S, summarise
from compiler.pipeline import context, plan
from compiler.planning import STROKE_RAMP_FRACTION, STROKE_RAMP_MAX_S, Planner
from compiler.resources import default_target
from compiler.rig import Rig, load_rig
from compiler.tempo_search import TempoSearch, search_tempo_scale

# Up to this many late notes, the tempo diagnostic also offers to keep the tempo and let them be late.
LOCAL_LATE_NOTES = 3
# Plans with rolls lifted where a phrase's trajectory was too fast, at most (each lifts them all at once).
MAX_ROLL_REPLANS = 4


@dataclass
class CompileResult:
    script: str
    report: dict
    diagnostics: list[Diagnostic]
    dumps: list[tuple[str, str]] = field(default_factory=list)
    pass_seconds: dict[str, float] = field(default_factory=dict)
    performance: Performance | None = None
    motion: MotionProgram | None = None


@contextmanager
def _no_cycle_collection():
    """The compile makes and drops hundreds of thousands of small IR objects, all freed by
    reference counting; the cyclic collector's passes over them cost 5-8 % of a compile. It is
    paused while compiling and runs again afterwards."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def compile_score(score_path: str | Path, opts: CompileOptions = CompileOptions(),
                  on_dump: Callable[[str, str], None] | None = None, observe: Observer | None = None) -> CompileResult:
    """Compile a MIDI file into a URScript program and its report; `observe` is told of every pass
    run (its name, input and output IR, start time), the sizing rounds' and the replans' too."""
    with _no_cycle_collection():
        return _compile(score_path, opts, on_dump, observe)


def _compile(score_path: str | Path, opts: CompileOptions, on_dump: Callable[[str, str], None] | None,
             observe: Observer | None) -> CompileResult:
    if opts.profile not in PROFILES:
        raise CelloccError(f"unknown profile {opts.profile!r}; valid: {', '.join(PROFILES)}")
    if opts.motion not in MOTION_CHOICES:
        raise CelloccError(f"unknown --motion {opts.motion!r}; valid: {', '.join(MOTION_CHOICES)}")
    if opts.crossings not in CROSSING_CHOICES:
        raise CelloccError(f"unknown --crossings {opts.crossings!r}; valid: {', '.join(CROSSING_CHOICES)}")
    if opts.dump_ir_after is not None and opts.dump_ir_after not in PASS_NAMES:
        raise CelloccError(f"--dump-ir-after {opts.dump_ir_after!r}: no such pass; valid: {', '.join(PASS_NAMES)}")
    diags: list[Diagnostic] = []
    dumps: list[tuple[str, str]] = []
    timings: dict[str, float] = {}

    latest: dict[str, object] = {}

    def after(name: str, ir_in, ir, t0: float) -> None:
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - t0
        latest[name] = ir  # the sizing rounds repeat passes: the last round's IR is dumped
        if observe is not None:
            observe(name, ir_in, ir, t0)

    rig = load_rig(opts.target or default_target())
    bowings = load_bowings(opts.bowings) if opts.bowings else None

    planner = Planner(rig, opts.profile, checks=opts.checks)
    fallbacks: list[Diagnostic] = []
    builds: dict = {}  # the phrases' trajectories by their content (passes.lowering.phrase_build)
    for attempt in range(MAX_ROLL_REPLANS + 1):
        diags = list(fallbacks)
        try:
            score, perf = plan(score_path, opts, rig, bowings, planner, diags, after)
        except CelloccError as exc:
            if not opts.no_roll_before or opts.no_roll_before == frozenset(range(len(score.notes))):
                raise  # the first plan, or the one without rolls: the compile's own failure
            # lifted rolls move the bow's places after them: a crossing there may have no path; lifted
            # everywhere, the places are those of a compile without rolls
            fallbacks.append(Diagnostic(Level.INFO, "legato-fallback",
                                        f"with the rolls too fast for the arm lifted, the plan fails ({exc.message}): "
                                        "every crossing is lifted"))
            opts = replace(opts, no_roll_before=frozenset(range(len(score.notes))))
            continue
        summary = summarise(perf, rig)
        if summary.late_notes and opts.timing == "strict":  # lifting rolls only adds time: refused now
            search = search_tempo_scale(score_path, opts, rig, bowings, planner, perf)
            late = summary.late
            listing = ", ".join(f"note {pn.note.index} (bar {pn.note.bar} beat {pn.note.beat:g}) "
                                f"{lat * 1000:.0f} ms late" for pn, lat in late[:8])
            more = f" and {len(late) - 8} more" if len(late) > 8 else ""
            raise TimingError(f"{len(late)} notes cannot start on time: {listing}{more}; "
                              f"{search.hint() + _local_alternative(late, opts.timing)}",
                              path=str(score_path), where=late[0][0].note.where)
        tempo_at = len(diags)  # the tempo diagnostic's place, once the plan that is lowered is known

        lowered: list[float] = []  # when the lowering started, once its program is verified
        try:  # verified, and timed, as every pass (the lowering of a plan whose rolls were too fast is not)
            prog = run_pass(Lower(planner, opts.motion, builds), perf, context(opts, rig), diags,
                            lambda name, _input, ir, t0: lowered.append(t0))
        except RollsTooFast as exc:
            if attempt == MAX_ROLL_REPLANS:
                raise  # internal: the last plan has no roll
            for n in sorted(exc.before_notes):
                fallbacks.append(Diagnostic(Level.INFO, "legato-fallback",
                                            f"the roll to {score.notes[n].name} is lifted instead: {exc.why[n]}",
                                            score.notes[n].where))
            # each plan lifts the rolls found too fast; the last lifts every one (new places bring new rolls)
            last = attempt == MAX_ROLL_REPLANS - 1
            forbid = frozenset(range(len(score.notes))) if last else opts.no_roll_before | exc.before_notes
            if last:
                fallbacks.append(Diagnostic(Level.INFO, "legato-fallback",
                                            f"after {MAX_ROLL_REPLANS} plans with rolls too fast for the arm, "
                                            "every crossing is lifted"))
            opts = replace(opts, no_roll_before=forbid)
            continue
        break
    prog = replace(prog, name=urscript.program_name(Path(score_path).stem))
    after("lowering", perf, prog, lowered[0])
    # the tempo search runs once, on the plan that is lowered (a plan whose rolls were too fast is not)
    held_scale: float | None = opts.tempo_scale
    search: TempoSearch | None = None
    if summary.late_notes:
        search = search_tempo_scale(score_path, opts, rig, bowings, planner, perf)
        held_scale = search.scale
        late = summary.late
        diags.insert(tempo_at, Diagnostic(
            Level.WARNING, "tempo",
            f"{len(late)} notes start late (at most {summary.max_lateness_s * 1000:.0f} ms"
            f"{', not recovered by the end' if summary.end_lateness_s > REPORT_THRESHOLD_S else ', each recovered'}"
            f"); {search.hint() + _local_alternative(late, opts.timing)}"))
    diags += planner.lift_diagnostics(perf.lifts)  # only where the program lifts

    if opts.dump_ir_after is not None:
        text = dump(latest[opts.dump_ir_after])
        dumps.append((opts.dump_ir_after, text))
        if on_dump:
            on_dump(opts.dump_ir_after, text)

    t0 = time.perf_counter()
    check = (check_motion(prog, perf, planner, rig) if opts.checks
             else MotionCheck(float("nan"), float("nan"), float("nan"), 0, None, float("nan")))
    timings["checks"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    table = note_table(perf, prog, planner)
    header, notes = _header(score_path, score, rig, perf, prog, opts, table)
    script = urscript.render(prog, header, urscript.event_lines(), notes, diags, refuse_large=opts.refuse_large)
    timings["backend"] = time.perf_counter() - t0
    report = build_report(score_path, score, rig, perf, prog, check, diags, opts, held_scale, planner, search)
    report["note_table"] = table
    report["roll_plans"] = attempt + 1  # plans made: the first, and one again each time rolls were too fast
    return CompileResult(script, report, diags, dumps, timings, perf, prog)


def _local_alternative(late, policy: str) -> str:
    """Where only a few notes are late, the other choice: keep the tempo, and those notes late."""
    if len(late) > LOCAL_LATE_NOTES:
        return ""
    notes = ", ".join(f"note {pn.note.index} (bar {pn.note.bar} beat {pn.note.beat:g}) start {lat * 1000:.0f} ms late"
                      for pn, lat in late)
    return (f"; or keep this tempo and let {notes}" if policy != "strict"
            else f"; or let {notes} (--timing recover)")


def note_table(perf: Performance, prog: MotionProgram, planner: Planner) -> list[dict]:
    """The report's `note_table`: one entry per note (what the score wrote, how it is bowed: bow speed
    between the strokes' ramps as planned, the note's force and sounding point, or the rig's defaults
    where no dynamics chose them); a double stop is two entries with one onset, each naming the other
    string in `double_stop`. The script's note table carries the same columns (one row a double stop)."""
    planned = _onsets_s(prog)
    rows = []
    for pn in perf.notes:
        n, p = pn.note, pn.playing
        if p is None:
            force = planner.bow_plan.force_n
            sp = float(planner.bow_plan.coordinates(pn.string, [pn.u_start]).sounding_point_m[0])
        else:
            force, sp = p.force_n, p.sounding_point_m
        rows.append({"index": n.index, "pitch": n.pitch, "name": note_name(n.pitch), "string": pn.string.value,
                     "bowing": pn.strokes[0].bow.value, "onset_s": round(n.onset_s, 6),
                     "duration_s": round(n.duration_s, 6), "bar": n.bar, "beat": n.beat,
                     "dynamic": None if n.dynamic is None else n.dynamic.value, "slur": n.slur,
                     "articulation": "+".join(a.value for a in n.articulations) or None,
                     "bow_speed_m_s": round(_stroke_speed_m_s(pn, planner), 4), "force_n": round(force, 4),
                     "sounding_point_m": round(sp, 5), "planned_onset_s": round(planned[n.index], 6),
                     "double_stop": None if pn.double_stop is None else pn.double_stop.value})
        if pn.double_stop is not None:  # its second note: the same onset, on the other string
            rows.append({**rows[-1], "pitch": n.double_stop_pitch, "name": note_name(n.double_stop_pitch),
                         "string": pn.double_stop.value, "double_stop": pn.string.value})
    return rows


def _stroke_speed_m_s(pn, planner: Planner) -> float:
    """The bow's planned speed between the ramps of its moves [m/s], over the note's strokes (each
    move of a stroke, lowering.stroke_places, starts and ends at rest)."""
    bow = cruise = 0.0
    for st in pn.strokes:
        places = [st.u_start] + stroke_places(planner, pn, st)
        d = st.share * pn.sounding.duration_s - st.press_s
        bow += st.length_m
        for a, b in zip(places, places[1:]):
            t = d * (abs(b - a) / abs(st.u_end - st.u_start) if st.u_end != st.u_start else 1.0 / (len(places) - 1))
            cruise += t - min(STROKE_RAMP_FRACTION * t, STROKE_RAMP_MAX_S)
    return bow / cruise if cruise > 0 else 0.0


def _note_rows(table: list[dict]) -> list[list[str]]:
    """The script's note table: the report's columns (contract.NOTE_COLUMNS), numbers formatted,
    names from closed vocabularies (note names, strings, enums): no text of the score's own."""
    f = urscript.fmt_num
    rows, done = [], set()
    for r in table:
        if r["index"] in done:  # a double stop's second entry: its row names the second string
            continue
        done.add(r["index"])
        rows.append([str(r["index"]), str(r["pitch"]), r["name"], r["string"], r["bowing"], f"{r['onset_s']:.6f}",
                     f"{r['duration_s']:.6f}", str(r["bar"]), f(r["beat"], 4), f"{r['planned_onset_s']:.6f}",
                     r["dynamic"] or "-", "-" if r["slur"] is None else str(int(r["slur"])), r["articulation"] or "-",
                     f(r["bow_speed_m_s"], 4), f(r["force_n"], 4), f(r["sounding_point_m"], 5)]
                    + ([] if r["double_stop"] is None else [r["double_stop"]]))
    return rows


def _header(score_path, score, rig: Rig, perf: Performance, prog: MotionProgram, opts: CompileOptions,
            table: list[dict]):
    p = prog.period_s
    planned_end = perf.notes[-1].sounding.end_s
    header = [
        ("cellocc-version", __version__),
        ("score", Path(score_path).name),
        ("score-sha256", score.source_sha256),
        ("title", urscript.sanitise_comment(score.title) or "-"),
        ("track", f"{score.track} {urscript.sanitise_comment(score.track_name) or '-'}"),
        ("target", rig.name),
        ("target-sha256", rig.sha256),
        ("profile", opts.profile),
        ("timing-policy", perf.timing_policy),
        ("tempo-scale", urscript.fmt_num(opts.tempo_scale)),
        ("duration-s", f"{planned_end:.6f}"),
        ("program-start-s", f"{prog.program_start_tick * p:.6f}"),
        ("program-duration-s", f"{prog.end_tick * p:.6f}"),
        ("start-joints-rad", urscript.fmt_vec(prog.q_start_rad)),
        ("rtde-frequency-hz", str(contract.RTDE_FREQUENCY_HZ)),
        ("rtde-fields", ",".join(contract.RTDE_FIELDS)),
        ("register-note-index", str(contract.REGISTER_NOTE_INDEX)),
        ("register-event", str(contract.REGISTER_EVENT)),
    ]
    return header, _note_rows(table)


def _onsets_s(prog: MotionProgram) -> dict[int, float]:
    """Program-clock onset of each note relative to score time 0, from its note-start mark."""
    return {m.note_index: (m.tick - prog.program_start_tick) * prog.period_s
            for m in prog.marks() if m.event in contract.NOTE_START_CODES}


def build_report(score_path, score, rig: Rig, perf: Performance, prog: MotionProgram, check: MotionCheck,
                 diags: list[Diagnostic], opts: CompileOptions, held_scale: float | None,
                 planner: Planner, search: TempoSearch | None = None) -> dict:
    onsets = _onsets_s(prog)
    errors = [abs(onsets[n.index] - n.onset_s) for n in score.notes]
    crossings = [t for t in perf.transitions if t.kind is TransitionKind.CROSSING]
    rolls = [t for t in perf.transitions if t.kind is TransitionKind.ROLL]
    ctimes = [t.span.duration_s for t in crossings]
    adjacent = [t.span.duration_s for t in crossings if abs(t.from_string.order - t.to_string.order) == 1]
    bounds = [t.lower_bound_s for t in crossings if t.lower_bound_s is not None]
    strokes = [st for pn in perf.notes for st in pn.strokes]
    splits, pen_error = _stroke_moves(perf, planner)
    summary = summarise(perf, rig)
    return {
        "cellocc_version": __version__,
        "score": {"path": str(score_path), "sha256": score.source_sha256, "notes": len(score.notes),
                  "duration_s": round(score.duration_s, 6), "tempo_scale": opts.tempo_scale},
        "target": {"name": rig.name, "path": rig.path, "sha256": rig.sha256},
        "profile": opts.profile,
        "timing_policy": perf.timing_policy,
        "notes": len(score.notes),
        "fingered_notes": sum(pn.fingered for pn in perf.notes),
        "crossings": len(crossings) + len(rolls),
        "rolls": len(rolls),  # crossings in contact (zero time on the score's clock); the rest lift
        "motion": opts.motion,
        "retakes": sum(t.kind is TransitionKind.RETAKE for t in perf.transitions),
        "rests": len(perf.rests),
        "bows": len(strokes),
        "bow_changes": sum(1 for a, b in zip(strokes, strokes[1:]) if a.bow is not b.bow),
        # down-bows on strong beats, marks kept, retakes, and why each note is bowed as it is
        "bowing": bowing_search.summary(perf, searches(perf, rig)),
        # junctions where a stroke is cut into more straight moves to keep its penetration (the
        # moves are rest to rest: the bow slows to a stop there), and the largest planned error
        "stroke_moves_split": splits,
        "max_penetration_error_m": _r(pen_error),
        "performance_duration_s": round(perf.notes[-1].sounding.end_s, 6),
        "program_duration_s": round(prog.end_tick * prog.period_s, 6),
        "max_onset_error_s": round(max(errors), 6),
        "late_notes": summary.late_notes,
        "shortened_notes": summary.shortened_notes,
        # the highest tempo scale, checked by re-planning, at which every onset holds
        "max_tempo_scale": held_scale,
        "tempo_search": None if search is None else search.to_json(),
        "crossing_time_s": {"max": _r(max(ctimes, default=None)), "median": _r(statistics.median(ctimes) if ctimes else None),
                            "adjacent_max": _r(max(adjacent, default=None))},
        "crossing_lower_bound_s": {"max": _r(max(bounds, default=None))},
        "min_clearance_m": _r(check.min_clearance_m),
        "min_body_clearance_m": _r(check.min_body_clearance_m),
        "max_joint_speed_rad_s": _r(check.max_joint_speed_rad_s),
        "max_joint_accel_rad_s2": _r(check.max_joint_accel_rad_s2),
        "max_tcp_speed_m_s": _r(check.max_tcp_speed_m_s),
        # continuous trajectories (their peaks are in the maxima above too): jerk only they have
        "trajectories": {"count": check.trajectories, "duration_s": round(check.trajectory_s, 6),
                         "max_joint_jerk_rad_s3": _r(check.max_joint_jerk_rad_s3)},
        "ik_branch_flips": check.ik_branch_flips,
        "max_torque_fraction": _r(check.max_torque_fraction),
        "min_manipulability_m3": {s.value: round(m, 6) for s, m in
                                  sorted(planner.line_manipulability.items(), key=lambda kv: kv[0].order)},
        "manipulability_threshold_m3": MANIPULABILITY_MIN_M3,
        "toppra_solves": planner.toppra_solves,
        "diagnostics": [d.to_json() for d in diags],
    }


def _stroke_moves(perf: Performance, planner: Planner) -> tuple[int, float]:
    """(extra moves, largest |penetration - planned| [m]) over the straight moves every stroke is
    lowered to (lowering.stroke_places; BowPlan.chord_errors_m at each move's samples)."""
    chords: dict[tuple, list[tuple[float, float]]] = {}  # (string, force, sounding point, partner): chords
    splits = 0
    for pn in perf.notes:
        p = pn.playing
        at = (None, None) if p is None else (max(p.force_start_n, p.force_end_n, p.attack_force_n),
                                             p.sounding_point_m)
        for st in pn.strokes:
            places = [st.u_start] + stroke_places(planner, pn, st)
            splits += len(places) - 2
            chords.setdefault((pn.string, *at, pn.double_stop), []).extend(zip(places, places[1:]))
    worst = 0.0
    for (s, f, sp, partner), pairs in chords.items():
        a = np.array(pairs)
        worst = max(worst, float(planner.bow_plan.chord_errors_m(s, a[:, 0], a[:, 1], f, sp, partner).max()))
    return splits, worst


def _r(x):
    return None if x is None else round(float(x), 6)
