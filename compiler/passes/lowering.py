"""Lowering: the timed performance becomes the robot program (motion IR)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from compiler import contract as ev
from compiler.errors import Diagnostic, IRVerificationError, KinematicsError
from compiler.ir.motion import Comment, Mark, MotionProgram, Move, MoveKind, Wait
from compiler.ir.performance import Performance, PerfNote, PerfRest, Transition, TransitionKind
from compiler.planning import (JOINT_RAMP_FRACTION, MIN_DISTANCE, STROKE_RAMP_FRACTION, STROKE_RAMP_MAX_S,
                               Planner, trapezoid_av)
from compiler.rig import Rig
from compiler.timing.bounds import trapezoid_time

# Heights [m] tried for the approach's and the retreat's waypoint above the strings (the first
# whose joint move to or from the safe pose keeps clear of the cello is taken; the checks refuse
# the program if none does).
_APPROACH_LIFTS_M = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)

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


def stroke_places(pl: Planner, pn: PerfNote, st) -> list[float]:
    """The bow fractions each move of a stroke ends at: Planner.stroke_pieces equal parts of it at
    the note's strongest force, the last at its end (a chord of the bow curve each, within the
    penetration tolerance); an accented note's first stroke begins with its attack's move."""
    p = pn.playing
    f, sp = (None, None) if p is None else (max(p.force_start_n, p.force_end_n, p.attack_force_n), p.sounding_point_m)
    k = int(pl.stroke_pieces(pn.string, [st.u_start], [st.u_end], f, sp)[0])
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


def _stroke_ends(perf: Performance, pl: Planner) -> dict:
    """{(string, u): (raw (8, 6), valid (8,))} the IK branches of every stroke move's end pose, solved
    in one batch (the lowering picks each one nearest the joints before it); singular wrists left out."""
    places = set()
    for pn in perf.notes:
        for i, st in enumerate(pn.strokes):
            at = stroke_places(pl, pn, st)
            places.update((pn.string, u, *place_contact(pn, i, j, at)) for j, u in enumerate(at))
    places = sorted(places, key=lambda k: (k[0].order, k[1], k[2] or 0.0, k[3] or 0.0))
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
    name = "lowering"

    def run(self, perf: Performance, rig: Rig, diags: list[Diagnostic]) -> MotionProgram:
        pl = self.planner
        period = rig.limits.control_period_s
        lim = rig.limits
        b = _Builder(period, [], pl.model.fk, 0, rig.safe_joints_rad.copy(), None)
        first = perf.notes[0]
        for s in {pn.string for pn in perf.notes}:
            pl.check_line(s)

        # Approach: from the safe pose, unhurried, to just above the first note, then seat.
        b.mark(ev.NO_NOTE, ev.IDLE, "program start")
        b.mark(ev.NO_NOTE, ev.APPROACH, "approach")
        p0 = first.playing  # seated at the first note's own force and sounding point
        seat = pl.pose_on(first.string, first.u_start, *((None, None) if p0 is None else
                                                          (p0.force_start_n, p0.sounding_point_m)))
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
        start_tick = b.tick

        def at(t_s: float) -> int:
            return start_tick + round(t_s / period)

        ends = _stroke_ends(perf, pl)
        for item in perf.items:
            if isinstance(item, PerfNote):
                self._note(b, item, at, pl, ends)
            elif isinstance(item, PerfRest):
                self._rest(b, item, at, pl, rig)
            elif isinstance(item, Transition):
                self._transition(b, item, at, pl)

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
        return MotionProgram(name="", period_s=period, q_start_rad=rig.safe_joints_rad.copy(),
                             tcp_pose=rig.tool.tcp_pose.copy(), payload_kg=rig.tool.payload_kg,
                             payload_cog_m=rig.tool.payload_cog_m.copy(), program_start_tick=start_tick,
                             instrs=tuple(b.instrs))

    @staticmethod
    def _note(b: _Builder, pn: PerfNote, at, pl: Planner, ends: dict) -> None:
        n = pn.note
        b.instrs.append(Comment(f"note {n.index}: {n.name} on {pn.string.value}, bar {n.bar} beat {n.beat:g}, "
                                f"{pn.strokes[0].bow.value}-bow"))
        span = pn.sounding
        b.wait(at(span.start_s), f"before note {n.index}")
        t = span.start_s
        last = len(pn.strokes) - 1
        for i, st in enumerate(pn.strokes):
            end_s = t + st.share * span.duration_s
            end_tick = at(end_s)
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
                pose = pl.pose_on(pn.string, u, *contact)
                raw, valid = ends.get((pn.string, u, *contact), (None, None))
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
        b.wait(at(span.end_s), f"end of note {n.index}")

    @staticmethod
    def _rest(b: _Builder, rest: PerfRest, at, pl: Planner, rig: Rig) -> None:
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
        b.instrs.append(_RestLift(b.tick, end, nxt, b.q, on, up))
        b.tick = end

    @staticmethod
    def _rest_lifts(b: _Builder, pl: Planner, rig: Rig) -> list:
        """b's instructions with every _RestLift lowered, their lifts planned in one batch."""
        slots = [ins for ins in b.instrs if isinstance(ins, _RestLift)]
        lifts = pl.tool_moves(np.array([s.q_on for s in slots]).reshape(-1, 6), np.array([s.up for s in slots]).reshape(-1, 6),
                              [f"lift for the rest before note {s.next_note}" for s in slots], rig.rests.lift_time_s)
        lowered = {id(s): s.lowered(lift, b) for s, lift in zip(slots, lifts)}
        return [x for ins in b.instrs for x in (lowered[id(ins)] if isinstance(ins, _RestLift) else (ins,))]

    @staticmethod
    def _transition(b: _Builder, tr: Transition, at, pl: Planner) -> None:
        plan = pl.checked(tr)
        b.wait(at(tr.span.start_s), f"before the {tr.kind.value} to note {tr.before_note}")
        crossing = tr.kind is not TransitionKind.RETAKE
        event = ev.crossing_event(tr.from_string, tr.to_string) if crossing else ev.RETAKE
        b.mark(tr.before_note, event, f"{tr.kind.value} to note {tr.before_note}")
        b.instrs.append(Comment(f"{tr.kind.value} {tr.from_string.value} -> {tr.to_string.value} "
                                f"(u {tr.u_from:.3f} -> {tr.u_to:.3f})"))
        end = at(tr.span.end_s)
        if end - b.tick != round(plan.duration_s / b.period_s):
            raise IRVerificationError(f"{tr.kind.value} to note {tr.before_note}: {end - b.tick} ticks planned "
                                      f"for a {plan.duration_s:.3f} s motion")
        for seg in plan.segments:
            b.move(seg.kind, seg.q_target_rad, seg.pose_target, b.tick + round(seg.duration_s / b.period_s),
                   f"{tr.kind.value} {seg.label}", seg.ramp_fraction)
        if crossing:  # in the period of the next note's START, which is what RTDE shows (as in the group's logs)
            b.mark(tr.before_note, ev.crossing_event(tr.from_string, tr.to_string, end=True),
                   f"{tr.kind.value} to note {tr.before_note} end")
