"""Lowering: the timed performance becomes the robot program (motion IR).

`--motion moves`: rest-to-rest movel strokes, movej/movel transitions (the planner's). `--motion
legato`: each phrase (notes joined by rolls or plain bow changes) is one continuous Trajectory
(compiler.legato.trajectory); lifts, retakes, rests, the approach and the retreat stay moves. A
phrase whose trajectory would pass the joint limits is lowered with moves instead (an info
diagnostic, `legato-fallback`, names it); one with rolls cannot be (a roll takes no time), so
RollsTooFast names the rolls over a limit (those whose time holds the over-limit segments; all of the
phrase's where one lies outside every roll) for the driver to lift them and plan again."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from compiler import contract as ev
from compiler.choices import DEFAULT_MOTION
from compiler.errors import CelloccError, Diagnostic, IRVerificationError, KinematicsError, Level
from compiler.ir.common import String, note_name
from compiler.ir.motion import Comment, Mark, MotionProgram, Move, MoveKind, Wait
from compiler.ir.performance import PHRASE_JOIN_S, Performance, PerfNote, PerfRest, Stage, Transition, TransitionKind
from compiler.kinematics.pose import matrix_to_pose
from compiler.passes.stroke_sizing import press_force_n
from compiler.planning import (JOINT_RAMP_FRACTION, MIN_DISTANCE, STROKE_RAMP_FRACTION, STROKE_RAMP_MAX_S,
                               Planner, trapezoid_av)
from compiler.passes.base import PassContext, PassResult
from compiler.rig import Rig
from compiler.timing.bounds import trapezoid_time

# Heights [m] tried for the approach's and the retreat's waypoint above the strings (the first
# whose joint move to or from the safe pose keeps clear of the cello is taken; the checks refuse
# the program if none does).
_APPROACH_LIFTS_M = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)
# With --motion legato the bow sits this long [s] on the first note before the score starts: the first
# phrase's lead (legato.trajectory.start_lead_s, 14 ms at mf) is taken from it.
START_LEAD_MAX_S = 0.04


class RollsTooFast(CelloccError):
    """Phrases with rolls whose trajectories pass the joint limits: the notes the rolls lead to."""

    def __init__(self, before_notes: frozenset[int], why: dict[int, str]):
        super().__init__(f"rolls before notes {sorted(before_notes)} are too fast for the arm")
        self.before_notes = before_notes
        self.why = why


def phrases(perf: Performance) -> list[list]:
    """The items grouped in order: a phrase is a list of notes and the rolls between them (notes
    joined by a roll, or by nothing: a bow change or a slur on the same string, back to back);
    every other item is alone."""
    out: list[list] = []
    open_phrase: list | None = None
    for item in perf.items:
        if isinstance(item, PerfNote):
            joined = open_phrase is not None and (
                isinstance(open_phrase[-1], Transition)
                or abs(open_phrase[-1].sounding.end_s - item.sounding.start_s) < PHRASE_JOIN_S)
            if joined:
                open_phrase.append(item)
            else:
                open_phrase = [item]
                out.append(open_phrase)
        elif isinstance(item, Transition) and item.kind is TransitionKind.ROLL and open_phrase is not None:
            open_phrase.append(item)
        else:
            open_phrase = None
            out.append([item])
    return out


def phrase_build(builds: dict | None, group: list, pl: Planner, rig: Rig, start_tick: int, q_start: np.ndarray,
                 label: str, *more) -> tuple:
    """(legato.trajectory.build of the phrase, why it cannot be played or None): why where its IK
    loses the path (no build) or a joint passes a limit. A phrase that can be played has its knots
    thinned (legato.knots.thinned: what is emitted and checked). builds ({content: result}) holds
    the results made before: the key is everything the build reads (the phrase's items, its start
    tick, the joints it starts from, its label and `more` arguments; the rig and the planner are
    the compile's)."""
    key = (tuple(group), start_tick, np.asarray(q_start, dtype=float).tobytes(), label, *more)
    if builds is not None and key in builds:
        return builds[key]
    from compiler.legato.knots import thinned
    from compiler.legato.trajectory import build, limit_fractions
    try:
        built = build(group, pl, rig, start_tick, q_start, label, *more)
        worst = max(("speed", built.speed_fraction), ("acceleration", built.accel_fraction),
                    ("jerk", built.jerk_fraction), key=lambda kv: kv[1])
        if worst[1] > 1.0:
            out = (built, f"its joint {worst[0]} would reach {worst[1]:.0%} of the rig's limit at note {built.worst_note}")
        else:
            thin = thinned(built.trajectory, rig.limits.control_period_s)
            frac = limit_fractions(thin, rig)
            # thinning keeps the quintics' peaks; the controller's refits (legato.replay) may differ
            if frac.max() <= 1.0:
                built = replace(built, trajectory=thin, segment_fractions=frac)
            out = (built, None)
    except KinematicsError as exc:
        out = (None, exc.message)
    if builds is not None:
        builds[key] = out
    return out


# An over-limit segment this close [s] to a roll's time (its lead and trail about the onset) is the
# roll's: the spline's knots are 16 ms apart outside a roll, and the motion runs some ms ahead.
ROLL_REACH_S = 0.05


def rolls_over(built, rolls: list[Transition], start_tick: int, rig: Rig) -> dict[int, str] | None:
    """{note a roll leads to: why} for the rolls of a phrase whose build (legato.trajectory.Built)
    passes a joint limit inside the roll's time (from lead_s before its onset to trail_s after,
    ROLL_REACH_S wider), each named by its worst figure; None where an over-limit segment is in no
    roll's time (a bow change's, say: lifting a roll would not cure it)."""
    traj, frac, period = built.trajectory, built.segment_fractions, rig.limits.control_period_s
    bad = np.flatnonzero(frac.max(axis=1) > 1.0)
    t0 = (traj.start_tick - start_tick + traj.knot_ticks[:-1]) * period  # on the phrase's clock
    t1 = (traj.start_tick - start_tick + traj.knot_ticks[1:]) * period
    lo = np.array([r.span.start_s - r.roll.lead_s for r in rolls])
    hi = np.array([r.span.start_s + r.roll.trail_s for r in rolls])
    # per bad segment and roll: how far apart their times are (0 where they overlap)
    gap = np.maximum(np.maximum(lo[None, :] - t1[bad, None], t0[bad, None] - hi[None, :]), 0.0)
    owner = np.argmin(gap, axis=1)
    if bad.size == 0 or (gap[np.arange(bad.size), owner] > ROLL_REACH_S).any():
        return None
    out: dict[int, str] = {}
    for k in np.unique(owner):
        mine = bad[owner == k]
        seg, what = np.unravel_index(int(np.argmax(frac[mine])), (mine.size, 3))
        out[rolls[k].before_note] = (f"its joint {('speed', 'acceleration', 'jerk')[what]} would reach "
                                     f"{frac[mine[seg], what]:.0%} of the rig's limit")
    return out


@dataclass
class _Builder:
    period_s: float
    instrs: list
    fk: object  # q (6,) -> TCP pose (6,): where a joint move leaves the tool
    tick: int = 0
    q: np.ndarray | None = None
    _pose: np.ndarray | None = None  # where the tool is; after a movej, found from q when first needed

    @property
    def pose(self) -> np.ndarray:
        if self._pose is None:
            self._pose = self.fk(self.q)
        return self._pose

    def mark(self, note: int, event: ev.Event, label: str) -> None:
        self.instrs.append(Mark(self.tick, note, event.code, label))

    def move(self, kind: MoveKind, q: np.ndarray, pose: np.ndarray | None, end_tick: int, label: str,
             ramp_fraction: float, ramp_max_s: float = math.inf) -> None:
        ticks = end_tick - self.tick
        if ticks <= 0:
            raise IRVerificationError(f"{label}: no time left for the move (tick {self.tick} -> {end_tick})")
        dur = ticks * self.period_s
        if kind is MoveKind.MOVEL:
            dist = float(np.linalg.norm(pose[:3] - self.pose[:3]))
        else:
            dist = float(np.max(np.abs(q - self.q)))
        if dist < MIN_DISTANCE:
            self.instrs.append(Wait(self.tick, ticks, label))
        else:
            a, v = trapezoid_av(dist, dur, min(ramp_fraction * dur, ramp_max_s))
            self.instrs.append(Move(kind, self.tick, ticks, q.copy(), None if pose is None else pose.copy(),
                                    a, v, label))
        self.tick = end_tick
        self.q = q
        self._pose = pose

    def wait(self, end_tick: int, label: str) -> None:
        if end_tick > self.tick:
            self.instrs.append(Wait(self.tick, end_tick - self.tick, label))
            self.tick = end_tick


def crossing_strings(tr: Transition) -> tuple[String, String]:
    """The strings a crossing's event names, left and landed on: its strings, or where one is the same
    (to or from a double stop on it), the second string that joins or leaves."""
    if tr.from_string is not tr.to_string:
        return tr.from_string, tr.to_string
    if tr.from_double_stop is None:
        return tr.from_string, tr.to_double_stop
    return tr.from_double_stop, tr.to_double_stop or tr.to_string


def stroke_places(pl: Planner, pn: PerfNote, st) -> list[float]:
    """The bow fractions each move of a stroke ends at: Planner.stroke_pieces equal parts of it at
    the note's strongest force, the last at its end (a chord of the bow curve each, within the
    penetration tolerance); an accented note's first stroke begins with its attack's move."""
    p = pn.playing
    f, sp = (None, None) if p is None else (max(p.force_start_n, p.force_end_n, p.attack_force_n), p.sounding_point_m)
    k = int(pl.stroke_pieces(pn.string, [st.u_start], [st.u_end], f, sp, pn.double_stop)[0])
    places = [st.u_start + j / k * (st.u_end - st.u_start) for j in range(1, k)] + [st.u_end]
    if p is not None and p.attack_s > 0 and st is pn.strokes[0] and pn.sounding is not None:
        fa = min(p.attack_s / (st.share * pn.sounding.duration_s), ATTACK_MAX_FRACTION)
        if fa < 1.0 / k:
            places.insert(0, st.u_start + fa * (st.u_end - st.u_start))
    return places


# An accent's attack takes at most this much of the note's first stroke.
ATTACK_MAX_FRACTION = 1.0 / 3.0


def place_contact(pn: PerfNote, i: int, j: int, places: list[float]) -> tuple[float | None, float | None]:
    """(force [N], sounding point [m]) the pose at the end of move j of stroke i (places from
    stroke_places) presses with: the note's hairpin line at that share of its bow travel, the
    attack's force at the end of the first move; (None, None): the rig's defaults."""
    p = pn.playing
    if p is None:
        return None, None
    if i == 0 and j == 0 and p.attack_s > 0:
        return p.attack_force_n, p.sounding_point_m
    travel = [abs(st.u_end - st.u_start) for st in pn.strokes]
    total = sum(travel)
    done = sum(travel[:i]) + abs(places[j] - pn.strokes[i].u_start)
    return p.force_at(done / total if total > 0 else 1.0), p.sounding_point_m


def _pressed_pose(pl: Planner, s: String, u: float, force_n: float, sounding_point_m: float,
                  at_sounding_point_m: float) -> np.ndarray:
    """The pose (6,) on s at bow fraction u with the penetration planned for force_n at
    sounding_point_m, but at_sounding_point_m from the bridge. A press after a note ends here
    (pn's place and sounding point, the next note's depth: a move along the hair's depth only), and
    an accent's attack after it (at the attack's force: a short move need not cross the strings'
    length to the new sounding point; the moves after it do)."""
    bp = pl.bow_plan
    c = bp.coordinates(s, [u], force_n, sounding_point_m)
    T = bp.bow.pose(s.order, c.hair_place_m, c.penetration_m, [at_sounding_point_m], c.inclination_deg,
                    c.skew_deg, c.tilt_deg)
    return matrix_to_pose(T, bp.near_rotvec[s.order])[0]


def _stroke_ends(perf: Performance, pl: Planner) -> dict:
    """{(string, u, force, sounding point, double-stop string or None): (raw (8, 6), valid (8,))} the IK
    branches of every stroke move's end pose, solved in one batch (the lowering picks each one nearest
    the joints before it); singular wrists left out."""
    places = set()
    for pn in perf.notes:
        for i, st in enumerate(pn.strokes):
            at = stroke_places(pl, pn, st)
            places.update((pn.string, u, *place_contact(pn, i, j, at), pn.double_stop) for j, u in enumerate(at))
    places = sorted(places, key=lambda k: (k[0].order, k[1], k[2] or 0.0, k[3] or 0.0,
                                            -1 if k[4] is None else k[4].order))
    if not places:
        return {}
    poses = np.array([pl.pose_on(*k) for k in places])
    raw, valid = pl.model.ik_raw_batch(poses, np.array([pl.q_ref(k[0])[5] for k in places]))
    singular = (np.abs(np.sin(raw[..., 4])) < 1e-9).any(-1)
    return {k: (raw[i], valid[i]) for i, k in enumerate(places) if not singular[i]}


@dataclass(frozen=True)
class _RestLift:
    """A rest the bow may lift for, from tick to end_tick (on the string at joints q_on, pose on)."""

    tick: int
    end_tick: int
    next_note: int
    q_on: np.ndarray
    on: np.ndarray
    up: np.ndarray

    def lowered(self, lift, like: _Builder) -> list:
        """Its instructions, given the planned lift (a Segment)."""
        b = _Builder(like.period_s, [], like.fk, self.tick, self.q_on, self.on)
        nxt, end = self.next_note, self.end_tick
        # the reseat runs the same straight line back with the same profile: the same time holds
        up_ticks = down_ticks = round(lift.duration_s / b.period_s)
        if up_ticks + down_ticks >= end - b.tick:  # the arm cannot lift and reseat in time: stay on the string
            b.mark(nxt, ev.REST, f"rest before note {nxt}")
            b.wait(end, f"rest before note {nxt}")
            return b.instrs
        b.mark(nxt, ev.REST_LIFTED, f"rest before note {nxt} (lifted)")
        b.move(MoveKind.MOVEL, lift.q_target_rad, self.up, b.tick + up_ticks, "rest lift", lift.ramp_fraction)
        b.wait(end - down_ticks, "rest")
        b.move(MoveKind.MOVEL, self.q_on, self.on, end, "rest reseat", lift.ramp_fraction)
        return b.instrs


@dataclass(frozen=True)
class Lower:
    """Needs timing; guarantees back-to-back moves on the tick grid whose starts match the planned times."""

    planner: Planner
    motion: str = DEFAULT_MOTION
    # the phrases' builds by content (phrase_build), kept by the driver across its plans (a plan that
    # lifts a roll changes only some phrases); None: none kept
    builds: dict | None = field(default=None, compare=False)
    name = "lowering"
    requires = Stage.TIMING
    stage = None  # MotionProgram.verify

    def run(self, perf: Performance, ctx: PassContext) -> PassResult:
        rig, diags = ctx.rig, []
        pl = self.planner
        period = rig.limits.control_period_s
        lim = rig.limits
        b = _Builder(period, [], pl.model.fk, 0, rig.safe_joints_rad.copy(), None)
        first = perf.notes[0]
        for s, partner in {(pn.string, pn.double_stop) for pn in perf.notes}:
            pl.check_line(s, partner)

        # Approach: from the safe pose, unhurried, to just above the first note, then seat.
        b.mark(ev.NO_NOTE, ev.IDLE, "program start")
        b.mark(ev.NO_NOTE, ev.APPROACH, "approach")
        p0 = first.playing  # seated at the first note's own force and sounding point
        seat = pl.pose_on(first.string, first.u_start, *((None, None) if p0 is None else
                                                          (p0.force_start_n, p0.sounding_point_m)),
                         partner=first.double_stop)
        # the approach comes down from higher where the joint move to just above would pass the cello
        for lift in _APPROACH_LIFTS_M:
            above = seat.copy()
            above[:3] += rig.crossing.lift_direction * max(rig.rests.lift_clearance_m, rig.crossing.clearance_m, lift)
            q_above = pl.q_at(above, pl.q_ref(first.string), "approach")
            if pl.joint_move_clear(b.q, q_above):
                break
        lead = float(np.max(np.abs(q_above - b.q)))
        t_app = float(trapezoid_time(lead, lim.approach_speed_rad_s, lim.approach_accel_rad_s2))
        b.instrs.append(Comment("approach from the safe pose"))
        b.move(MoveKind.MOVEJ, q_above, None, b.tick + max(1, math.ceil(t_app / period)), "approach",
               JOINT_RAMP_FRACTION)
        sg = pl.tool_move(q_above, seat, "seat on the first note", rig.rests.lift_time_s)
        b.move(MoveKind.MOVEL, sg.q_target_rad, seat, b.tick + round(sg.duration_s / period), "seat", sg.ramp_fraction)
        if self.motion == "legato":  # seated a moment before the score starts: a phrase's lead (_phrase)
            b.wait(b.tick + round(START_LEAD_MAX_S / period), "seated before the first note")
        start_tick = b.tick

        def at(t_s: float) -> int:
            return start_tick + round(t_s / period)

        ends = _stroke_ends(perf, pl)
        too_fast: dict[int, str] = {}
        for group in phrases(perf):
            item = group[0]
            if isinstance(item, PerfNote):
                # double stops are drawn with moves (the trajectory's poses are single-string ones)
                legato = self.motion == "legato" and not any(x.double_stop for x in group if isinstance(x, PerfNote))
                if legato and self._phrase(b, group, at, pl, rig, diags, too_fast, self.builds):
                    continue
                pressed_at = None
                for k, pn in enumerate(group):  # a note followed directly (a bow change) may press for the next
                    nxt = group[k + 1] if k + 1 < len(group) and isinstance(group[k + 1], PerfNote) else None
                    pressed_at = self._note(b, pn, at, pl, ends, nxt if self.motion == "moves" else None, pressed_at)
            elif isinstance(item, PerfRest):
                self._rest(b, item, at, pl, rig, round(START_LEAD_MAX_S / period) if self.motion == "legato" else 0)
            elif isinstance(item, Transition):
                self._transition(b, item, at)
        if too_fast:
            raise RollsTooFast(frozenset(too_fast), too_fast)

        b.instrs = self._rest_lifts(b, pl, rig)
        last = perf.notes[-1]
        b.mark(ev.NO_NOTE, ev.RETREAT, "retreat")
        b.instrs.append(Comment("lift clear and return to the safe pose"))
        # lifted higher first where the joint move home from just above would pass the cello
        for lift in _APPROACH_LIFTS_M:
            off = b.pose.copy()
            off[:3] += rig.crossing.lift_direction * max(rig.rests.lift_clearance_m, rig.crossing.clearance_m, lift)
            sg = pl.tool_move(b.q, off, f"lift after note {last.note.index}", rig.rests.lift_time_s)
            if pl.joint_move_clear(sg.q_target_rad, rig.safe_joints_rad):
                break
        b.move(MoveKind.MOVEL, sg.q_target_rad, off, b.tick + round(sg.duration_s / period), "lift off", sg.ramp_fraction)
        lead = float(np.max(np.abs(rig.safe_joints_rad - b.q)))
        t_ret = float(trapezoid_time(lead, lim.approach_speed_rad_s, lim.approach_accel_rad_s2))
        b.move(MoveKind.MOVEJ, rig.safe_joints_rad.copy(), None, b.tick + max(1, math.ceil(t_ret / period)),
               "retreat", JOINT_RAMP_FRACTION)
        b.mark(ev.NO_NOTE, ev.PROGRAM_END, "end")
        return PassResult(MotionProgram(name="", period_s=period, q_start_rad=rig.safe_joints_rad.copy(),
                                        tcp_pose=rig.tool.tcp_pose.copy(), payload_kg=rig.tool.payload_kg,
                                        payload_cog_m=rig.tool.payload_cog_m.copy(), program_start_tick=start_tick,
                                        instrs=tuple(b.instrs)), tuple(diags))

    @staticmethod
    def _phrase(b: _Builder, group: list, at, pl: Planner, rig: Rig, diags: list[Diagnostic],
                too_fast: dict[int, str], builds: dict | None = None) -> bool:
        """The phrase as one Trajectory (True), or False where it must be lowered with moves (a note
        diagnostic says why; a phrase with rolls records the rolls to lift in too_fast instead)."""
        notes = [it for it in group if isinstance(it, PerfNote)]
        first, last = notes[0].note, notes[-1].note
        label = f"phrase of notes {first.index}-{last.index}"
        b.wait(at(notes[0].sounding.start_s), f"before note {first.index}")
        # the arm waits seated before the phrase: the trajectory may start that early (from rest, so that
        # the bow slides fast enough to sound at the onset)
        idle = b.instrs[-1].duration_ticks if isinstance(b.instrs[-1], Wait) and b.instrs[-1].end_tick == b.tick else 0
        rolls = [it for it in group if isinstance(it, Transition)]
        built, why = phrase_build(builds, group, pl, rig, at(0.0), b.q, label, idle)
        if why is not None:
            if rolls:  # lowered again by the driver with these rolls lifted; here the builder skips the phrase
                over = None if built is None else rolls_over(built, rolls, at(0.0), rig)
                too_fast.update(over if over is not None else {r.before_note: why for r in rolls})
                end = notes[-1]
                b._pose = pl.pose_on(end.string, end.u_end)
                b.q = pl.q_at(b._pose, b.q, label)
                b.tick = at(end.sounding.end_s)
                return True
            diags.append(Diagnostic(Level.INFO, "legato-fallback",
                                    f"notes {first.index}-{last.index} played with moves: {why}", first.where))
            return False
        traj = built.trajectory
        lead = b.tick - traj.start_tick
        if lead:  # taken from the wait before
            w = b.instrs.pop()
            if w.duration_ticks > lead:
                b.instrs.append(Wait(w.start_tick, w.duration_ticks - lead, w.label))
        b.instrs.append(Comment(f"{label}: {first.name} .. {last.name}, one continuous motion"))
        b.instrs.append(traj)
        b.tick, b.q, b._pose = traj.end_tick, traj.q_rad[-1].copy(), None
        b.instrs.extend(built.after)
        b.wait(at(notes[-1].sounding.end_s), f"end of note {last.index}")
        return True

    @staticmethod
    def _note(b: _Builder, pn: PerfNote, at, pl: Planner, ends: dict, nxt: PerfNote | None = None,
              pressed_at: float | None = None) -> float | None:
        """pn's strokes as straight moves; where its last stroke has a press (sized for nxt, the note
        its bow changes to: stroke_sizing.press_time_s), the stroke ends that much sooner and, after
        the END flag, the bow stands and presses to nxt's depth; the sounding point [m] it pressed at
        is returned (None: no press). pressed_at: the one the press before pn left the bow at."""
        n = pn.note
        with_ds = "" if pn.double_stop is None else \
            f" with {note_name(n.double_stop_pitch)} on {pn.double_stop.value} (double stop)"
        b.instrs.append(Comment(f"note {n.index}: {n.name} on {pn.string.value}{with_ds}, bar {n.bar} beat {n.beat:g}, "
                                f"{pn.strokes[0].bow.value}-bow"))
        span = pn.sounding
        b.wait(at(span.start_s), f"before note {n.index}")
        t = span.start_s
        last = len(pn.strokes) - 1
        for i, st in enumerate(pn.strokes):
            end_s = t + st.share * span.duration_s
            end_tick = at(end_s)
            press_ticks = round(st.press_s / b.period_s) if i == last and nxt is not None else 0
            if press_ticks and end_tick - b.tick > 2 * press_ticks + 1:
                end_tick -= press_ticks
            else:
                press_ticks = 0  # none sized, or a retake between: drawn over the next note's first move
            if i == last and end_tick - b.tick > 1:
                end_tick -= 1  # the note's END flag gets the last control period (below)
            if i == 0:
                b.mark(n.index, ev.note_event(pn.string), f"note {n.index}")
            else:
                b.mark(n.index, ev.BOW_CHANGE, f"note {n.index} bow change")
            # a long stroke is several straight moves, rest to rest: each keeps the penetration
            places = stroke_places(pl, pn, st)
            start_tick = b.tick
            travel = st.u_end - st.u_start
            for j, u in enumerate(places, 1):
                contact = place_contact(pn, i, j - 1, places)
                pose = pl.pose_on(pn.string, u, *contact, partner=pn.double_stop)
                attack = i == 0 and j == 1 and len(places) > 1 and pn.playing is not None and pn.playing.attack_s > 0
                if attack and pressed_at is not None:
                    pose = _pressed_pose(pl, pn.string, u, *contact, pressed_at)
                    contact = None  # no precomputed IK branches for it
                raw, valid = (None, None) if contact is None else ends.get((pn.string, u, *contact, pn.double_stop),
                                                                           (None, None))
                if raw is None:  # at a wrist singularity ik_near takes the previous wrist 3
                    q = pl.q_at(pose, b.q, f"note {n.index}", n.where)
                else:
                    try:
                        q = pl.model.ik_near_raw(raw, valid, b.q)
                    except KinematicsError:  # out of reach: ik_near says where and how far
                        q = pl.q_at(pose, b.q, f"note {n.index}", n.where)
                label = f"note {n.index} stroke {i}" + (f" part {j}/{len(places)}" if len(places) > 1 else "")
                # each move's time in proportion to its bow (an attack's move is short)
                share = (u - st.u_start) / travel if travel else j / len(places)
                b.move(MoveKind.MOVEL, q, pose, start_tick + round(share * (end_tick - start_tick)), label,
                       STROKE_RAMP_FRACTION, STROKE_RAMP_MAX_S)
            t = end_s
        # The END flag, a period before whatever comes next: RTDE samples once per period, and a flag
        # written in the same period as the next START would never show (the group's logs show every
        # note's END). The bow stands on the string for that period, as at any bow change.
        b.mark(n.index, ev.note_event(pn.string, end=True), f"note {n.index} end")
        if press_ticks:
            pose = _pressed_pose(pl, pn.string, pn.strokes[-1].u_end, press_force_n(nxt), nxt.playing.sounding_point_m,
                                 pn.playing.sounding_point_m)
            q = pl.q_at(pose, b.q, f"note {n.index} press for note {nxt.note.index}", n.where)
            b.move(MoveKind.MOVEL, q, pose, b.tick + press_ticks, f"note {n.index} press for note {nxt.note.index}",
                   0.5)
        b.wait(at(span.end_s), f"end of note {n.index}")
        return pn.playing.sounding_point_m if press_ticks else None

    @staticmethod
    def _rest(b: _Builder, rest: PerfRest, at, pl: Planner, rig: Rig, land_ticks: int = 0) -> None:
        """land_ticks (legato): a lifted rest reseats up to this early where it has the time, so that the
        phrase after it can start from rest before its onset (its lead, taken from the wait)."""
        end = at(rest.span.end_s)
        if end <= b.tick:
            return
        nxt = rest.after_note + 1
        if not rest.lifted:
            b.mark(nxt, ev.REST, f"rest before note {nxt}")
            b.wait(end, f"rest before note {nxt}")
            return
        on = b.pose.copy()
        up = on.copy()
        up[:3] += rig.crossing.lift_direction * rig.rests.lift_clearance_m
        # the lift's time is planned for all rests at once (_RestLift.lowered); the rest ends reseated
        land = min(land_ticks, max(0, end - b.tick - round(4 * rig.rests.lift_time_s / b.period_s)))
        b.instrs.append(_RestLift(b.tick, end - land, nxt, b.q, on, up))
        b.tick = end - land
        b.wait(end, f"seated before note {nxt}")

    @staticmethod
    def _rest_lifts(b: _Builder, pl: Planner, rig: Rig) -> list:
        """b's instructions with every _RestLift lowered, their lifts planned in one batch."""
        slots = [ins for ins in b.instrs if isinstance(ins, _RestLift)]
        lifts = pl.tool_moves(np.array([s.q_on for s in slots]).reshape(-1, 6), np.array([s.up for s in slots]).reshape(-1, 6),
                              [f"lift for the rest before note {s.next_note}" for s in slots], rig.rests.lift_time_s)
        lowered = {id(s): s.lowered(lift, b) for s, lift in zip(slots, lifts)}
        return [x for ins in b.instrs for x in (lowered[id(ins)] if isinstance(ins, _RestLift) else (ins,))]

    @staticmethod
    def _transition(b: _Builder, tr: Transition, at) -> None:
        plan = tr.path  # the timing pass's exact round chose it
        if plan is None:
            raise IRVerificationError(f"{tr.kind.value} to note {tr.before_note}: no planned path to lower")
        b.wait(at(tr.span.start_s), f"before the {tr.kind.value} to note {tr.before_note}")
        crossing = tr.kind is not TransitionKind.RETAKE
        a, z = crossing_strings(tr)
        event = ev.crossing_event(a, z) if crossing else ev.RETAKE
        b.mark(tr.before_note, event, f"{tr.kind.value} to note {tr.before_note}")
        b.instrs.append(Comment(f"{tr.kind.value} {tr.from_string.value} -> {tr.to_string.value} "
                                f"(u {tr.u_from:.3f} -> {tr.u_to:.3f})"))
        end = at(tr.span.end_s)
        if end - b.tick != round(plan.duration_s / b.period_s):
            raise IRVerificationError(f"{tr.kind.value} to note {tr.before_note}: {end - b.tick} ticks planned "
                                      f"for a {plan.duration_s:.3f} s motion")
        for seg in plan.moves:
            b.move(seg.kind, seg.q_target_rad, seg.pose_target, b.tick + round(seg.duration_s / b.period_s),
                   f"{tr.kind.value} {seg.label}", seg.ramp_fraction)
        if crossing:  # in the period of the next note's START, which is what RTDE shows (as in the group's logs)
            b.mark(tr.before_note, ev.crossing_event(a, z, end=True),
                   f"{tr.kind.value} to note {tr.before_note} end")
