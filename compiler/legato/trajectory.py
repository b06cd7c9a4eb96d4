"""One phrase as one continuous joint trajectory (`Trajectory`, compiler/ir/motion.py).

A phrase is a maximal run of notes joined by rolls or plain bow changes (no rest, lift or retake
inside), timed on the score's clock. It is built in bow coordinates and mapped to joints:

1. each stroke's bow fraction b(t) (time_law.StrokeLaw: ramps at rest at the phrase's ends,
   through zero speed at a bow change, continuous through a slur);
2. around each roll, the roll phase (rolls.roll_phase, from the transition's RollPlan) and
   compiler.roll.roll_transforms, the force tapered to the rig's crossing force at the double
   stop (rolls.roll_force); elsewhere BowPlan.transforms on the note's string;
3. TCP poses every KNOT_TICKS ticks (ROLL_KNOT_TICKS inside a roll), IK along them near the
   previous sample (UR5eModel.ik_path, the controller's incremental rule);
4. a quintic interpolating B-spline of the joints through them with speed and acceleration 0 at
   both ends (scipy), whose q, qd, qdd at the samples are the trajectory's knots.

`build` also returns the trajectory's peak joint speed and acceleration as fractions of the
rig's limits, sampled at every tick, so that lowering can fall back to moves where it is over.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from compiler import contract as ev
from compiler.errors import KinematicsError
from compiler.ir.common import String
from compiler.ir.motion import Mark, Trajectory
from compiler.ir.performance import PerfNote, Transition, TransitionKind
from compiler.legato.rolls import roll_force, roll_phase
from compiler.legato.time_law import End, StrokeLaw
from compiler.motion_model import quintic_extrema

KNOT_TICKS = 8
# The motion runs this much ahead of the marks, besides the controller's dead time in speed mode
# (SpeedControlModel.dead_time_ticks: the arm trails the commanded path): a bow change passes
# through zero speed, and the bow is below contact.min_bow_speed_m_s for about this long after it
# (2 r v_min / (pi V) at a 50 ms ramp, 0.08 m/s, 0.01 m/s: 4 ms). So the sound starts at the mark.
SOUNDING_LEAD_S = 0.004
# The lead is taken up over this share of a phrase (at most WARP_MAX_S) after it starts, and given
# back before it ends: the law's clock never runs slower than 1 - 1.9 lead / span (0.85 at 100 ms).
WARP_SHARE = 0.25
WARP_MAX_S = 0.1
ROLL_KNOT_TICKS = 2
# scipy's quintic spline needs at least this many samples
MIN_KNOTS = 6


@dataclass(frozen=True, slots=True)
class _Piece:
    """One stroke of the phrase on the score clock."""

    note: PerfNote
    index: int  # of the stroke within its note
    string: String
    u_start: float
    u_end: float
    t0_s: float
    t1_s: float
    law: StrokeLaw


@dataclass(frozen=True, slots=True)
class Built:
    trajectory: Trajectory
    speed_fraction: float  # peak |qd| / the joint's limit, over joints and ticks
    accel_fraction: float
    jerk_fraction: float
    worst_note: int  # the note at the worst peak
    after: list  # marks at the trajectory's end tick: ordinary Marks after it


def phrase_pieces(items: list) -> list[_Piece]:
    """The phrase's strokes with their times and time laws."""
    notes = [it for it in items if isinstance(it, PerfNote)]
    raw = []
    for pn in notes:
        t = pn.sounding.start_s
        for i, st in enumerate(pn.strokes):
            t1 = t + st.share * pn.sounding.duration_s
            raw.append((pn, i, st, t, t1))
            t = t1
    out = []
    for k, (pn, i, st, t0, t1) in enumerate(raw):
        ends = []
        for j in (k - 1, k + 1):
            if not 0 <= j < len(raw):
                ends.append((End.REST, 0.0))
            elif raw[j][2].bow is not st.bow:
                ends.append((End.CHANGE, 0.0))
            else:  # a slur: both strokes share the mean of their mean speeds
                o = raw[j]
                v = 0.5 * (st.length_m / (t1 - t0) + o[2].length_m / (o[4] - o[3]))
                ends.append((End.CONT, v))
        law = StrokeLaw.make(t1 - t0, st.length_m, ends[0][0], ends[1][0], ends[0][1], ends[1][1])
        out.append(_Piece(pn, i, pn.string, st.u_start, st.u_end, t0, t1, law))
    return out


def build(items: list, pl, rig, start_tick: int, q_start: np.ndarray, label: str, idle_ticks: int = 0) -> Built:
    """The phrase's Trajectory from q_start (where the arm is, on the first note's first place),
    starting at the tick of its first onset, or up to idle_ticks before it (the arm waits there,
    seated) so that the bow, starting from rest, sounds at the onset (`start_lead_s`). items: its
    notes and rolls, in order. Raises KinematicsError where the IK loses the path (out of reach,
    or a branch flip)."""
    period = rig.limits.control_period_s
    pieces = phrase_pieces(items)
    rolls = [it for it in items if isinstance(it, Transition) and it.kind is TransitionKind.ROLL]

    def tick(t_s: float) -> int:
        return start_tick + round(t_s / period)

    from compiler.sim.urscript.speed_control import SpeedControlModel

    dead_s = SpeedControlModel.of_rig(rig).dead_time_ticks * period  # the rig's fitted one
    ahead_s = dead_s + SOUNDING_LEAD_S
    lead_ticks = min(int(idle_ticks), math.ceil(start_lead_s(pieces[0].law, rig.contact.min_bow_speed_m_s,
                                                               dead_s + period) / period - 1e-9))
    t0, t1 = tick(pieces[0].t0_s) - lead_ticks, tick(pieces[-1].t1_s)
    ticks = set(range(t0, t1, KNOT_TICKS)) | {t1}
    for r in rolls:
        zero = r.span.start_s + SOUNDING_LEAD_S
        a, b = tick(zero - r.roll.lead_s - ahead_s), tick(zero + r.roll.trail_s - ahead_s) + 1
        ticks |= set(range(max(t0, a), min(t1, b) + 1, ROLL_KNOT_TICKS))
    if len(ticks) < MIN_KNOTS:
        ticks = set(range(t0, t1 + 1))
    knots = np.array(sorted(ticks))
    t_s = (knots - start_tick) * period
    T = _poses(pieces, rolls, pl, motion_clock(t_s, pieces[0].t0_s, pieces[-1].t1_s, ahead_s, lead_ticks * period))
    res = pl.model.ik_path(T, q_start)
    if res.branch_flips:
        i = res.branch_flips[0]
        raise KinematicsError(f"{label}: the IK branch flips at {t_s[i]:.3f} s")
    q = np.array(res.q)
    q[0] = q_start
    from scipy.interpolate import make_interp_spline  # scipy comes with toppra; imported when used

    zero = np.zeros(6)
    tk = (knots - knots[0]) * period
    spline = make_interp_spline(tk, q, k=5, bc_type=([(1, zero), (2, zero)], [(1, zero), (2, zero)]))
    qd, qdd = spline(tk, 1), spline(tk, 2)
    qd[[0, -1]] = 0.0
    qdd[[0, -1]] = 0.0
    marks = _marks(items, tick)
    inside = tuple(m for m in marks if m.tick < t1)
    traj = Trajectory(int(knots[0]), knots - knots[0], q, qd, qdd, inside, label)
    # the exact peaks compiler.checks judges the trajectory by (one implementation of them)
    ext = quintic_extrema(traj.coefficients(period), np.diff(traj.knot_ticks) * period)
    lim = rig.limits
    v = ext.qd_peak / lim.joint_speed_max_rad_s
    a = ext.qdd_peak / lim.joint_accel_max_rad_s2
    j = ext.jerk_peak / lim.joint_jerk_max_rad_s3
    worst_seg = int(np.argmax(np.maximum(np.maximum(v, a), j).max(axis=1)))
    return Built(traj, float(v.max()), float(a.max()), float(j.max()),
                 _note_at(pieces, (int(traj.knot_ticks[worst_seg]) + traj.start_tick - start_tick) * period),
                 marks[len(inside):])


def motion_clock(t_s: np.ndarray, start_s: float, end_s: float, ahead_s: float, lead_s: float = 0.0) -> np.ndarray:
    """The time law's clock at the marks' times t_s: ahead_s ahead inside the phrase, on time at its
    end (where it stops at rest), the lead given back smoothly over WARP_SHARE of the phrase (at most
    WARP_MAX_S); at its start lead_s ahead (0: on time; the trajectory then starts lead_s before
    start_s, at rest), changed to ahead_s as smoothly over as long."""
    span = min(WARP_SHARE * (end_s - start_s), WARP_MAX_S)

    def smooth(x: np.ndarray) -> np.ndarray:
        x = np.clip(x / span, 0.0, 1.0)
        return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))  # smootherstep: C2, flat at both ends

    first = t_s - start_s < end_s - t_s
    return t_s + np.where(first, lead_s + (ahead_s - lead_s) * smooth(t_s - start_s), ahead_s * smooth(end_s - t_s))


def start_lead_s(law: StrokeLaw, min_speed_m_s: float, late_s: float) -> float:
    """How long before its onset a stroke from rest must start for the bow to slide at least
    min_speed_m_s at the onset when the arm follows late_s behind the commanded motion (the
    controller's dead time and the sample's backward difference): late_s plus the time its ramp
    takes to reach that speed; 0 for a stroke that does not start from rest."""
    if law.start is not End.REST or law.cruise_m_s <= min_speed_m_s:
        return 0.0
    # the raised-cosine ramp v = V (1 - cos(pi t / r)) / 2 (time_law) reaches v at r / pi acos(1 - 2 v / V)
    return late_s + law.r0_s / math.pi * math.acos(1.0 - 2.0 * min_speed_m_s / law.cruise_m_s)


def _note_at(pieces: list[_Piece], t_s: float) -> int:
    for p in pieces:
        if t_s < p.t1_s:
            return p.note.note.index
    return pieces[-1].note.note.index


def _poses(pieces: list[_Piece], rolls: list[Transition], pl, t_s: np.ndarray) -> np.ndarray:
    """T_base_tcp (n, 4, 4) at score times t_s (n,)."""
    starts = np.array([p.t0_s for p in pieces])
    which = np.clip(np.searchsorted(starts, t_s, side="right") - 1, 0, len(pieces) - 1)
    b = np.empty(len(t_s))
    for k, p in enumerate(pieces):
        sel = which == k
        L = p.law.length_m
        frac = p.law.distance_m(t_s[sel] - p.t0_s) / L if L > 0 else np.zeros(int(sel.sum()))
        b[sel] = p.u_start + (p.u_end - p.u_start) * frac
    b = np.clip(b, 0.0, 1.0)
    # per-note force and sounding point (PerfNote.playing, the dynamics pass); None: the rig's
    force, point = _playing(pieces, which)
    if force is not None:  # a note without them plays the plan's
        force = np.where(np.isnan(force), pl.bow_plan.force_n, force)
        for k, p in enumerate(pieces):
            sel = (which == k) & np.isnan(point)
            if sel.any():
                point[sel] = pl.bow_plan.coordinates(p.string, b[sel]).sounding_point_m
    out = np.empty((len(t_s), 4, 4))
    rolled = np.zeros(len(t_s), dtype=bool)
    for r in rolls:
        # the double stop where the arm is at the onset: the clock runs SOUNDING_LEAD_S ahead of it
        on, zero = r.span.start_s, r.span.start_s + SOUNDING_LEAD_S
        sel = (t_s > zero - r.roll.lead_s) & (t_s < zero + r.roll.trail_s)
        if sel.any():
            from compiler.roll import crossing_place, departure_place, roll_transforms
            phase = roll_phase(r.roll, t_s[sel] - zero)
            phase = np.where(t_s[sel] >= zero, np.maximum(phase, 1e-12), np.minimum(phase, 0.0))
            # the bow lightens to the crossing force at the double stop, from the note's own force
            note_force = np.full(int(sel.sum()), pl.bow_plan.force_n) if force is None else force[sel]
            taper = roll_force(r.roll, phase, note_force, pl.rig.crossing.crossing_force_n)
            sp = None if point is None else point[sel]
            # roll_transforms reads b on the string the phase is on; from the clock's onset on, the
            # strokes' b is of to_s: between it and the double stop, mapped back (and the other way)
            bs, after = b[sel], t_s[sel] >= on
            back, ahead = after & (phase <= 0.0), ~after & (phase > 0.0)
            for m, place in ((back, departure_place), (ahead, crossing_place)):
                if m.any():
                    bs[m] = place(pl.bow_plan, r.from_string, r.to_string, bs[m], force_n=taper[m],
                                  sounding_point_m=None if sp is None else sp[m])
            out[sel] = roll_transforms(pl.bow_plan, r.from_string, r.to_string, bs, phase, force_n=taper,
                                       sounding_point_m=sp)
            rolled |= sel
    for k, p in enumerate(pieces):
        sel = (which == k) & ~rolled
        if sel.any():
            extra = {} if force is None else {"force_n": force[sel], "sounding_point_m": point[sel]}
            out[sel] = pl.bow_plan.transforms(p.string, b[sel], **extra)
    return out


def _playing(pieces: list[_Piece], which: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Per sample, the force [N] and sounding point [m] of its note's `playing` (NaN where a note has
    none), or (None, None) where no note of the phrase has them."""
    plays = [p.note.playing for p in pieces]
    if all(x is None for x in plays):
        return None, None

    def col(name: str) -> np.ndarray:
        v = np.array([np.nan if x is None else getattr(x, name) for x in plays])
        return v[which]

    return col("force_n"), col("sounding_point_m")


def _marks(items: list, tick) -> list[Mark]:
    """The register writes lowering writes for these notes with moves, at their ticks: each
    note's START at its onset, BOW_CHANGE at each later stroke, its END flag in its last period.
    A roll writes no crossing flags: verify judges a crossing's segment as a lift (clear of
    every string), and the next note's START names the new string at the onset."""
    out: list[Mark] = []
    for pn in (it for it in items if isinstance(it, PerfNote)):
        n = pn.note
        t, start = pn.sounding.start_s, tick(pn.sounding.start_s)
        out.append(Mark(start, n.index, ev.note_event(pn.string).code, f"note {n.index}"))
        for st in pn.strokes[:-1]:
            t += st.share * pn.sounding.duration_s
            out.append(Mark(tick(t), n.index, ev.BOW_CHANGE.code, f"note {n.index} bow change"))
        end = tick(pn.sounding.end_s)
        out.append(Mark(end - 1 if end - start > 1 else end, n.index, ev.note_event(pn.string, end=True).code,
                        f"note {n.index} end"))
    return out
