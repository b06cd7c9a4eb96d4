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
from compiler.legato.rocks import held_pairs, held_transforms, landing_offsets, paths
from compiler.legato.replay import segment_peaks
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
# The start's offset (see build) fades out over at least this [s].
START_FADE_MIN_S = 0.05
# A change of force or sounding point between notes on one string blends over this either side of the
# onset [s], at most this share of either note (see _playing).
NOTE_BLEND_S = 0.15
NOTE_BLEND_SHARE = 0.45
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
    segment_fractions: np.ndarray  # (segments, 3): limit_fractions of the trajectory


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
    return _matched_changes(out)


# Rounds of matching the two sides' accelerations at bow changes (each round resizes the faster side).
MATCH_ROUNDS = 3


def _matched_changes(pieces: list[_Piece]) -> list[_Piece]:
    """The pieces with each bow change's faster side ramped longer (within its share), so that both sides
    reach zero speed at the same acceleration: at equal ramps they differ as their speeds do, and the
    step is a spike of jerk (notes at p then mf around a change at the frog: 105 % of the shoulder's
    jerk cap)."""
    out = list(pieces)
    for _ in range(MATCH_ROUNDS):
        for k in range(1, len(out)):
            a, b = out[k - 1], out[k]
            if a.law.end is not End.CHANGE or b.law.start is not End.CHANGE:
                continue
            acc_a, acc_b = a.law.change_accel_m_s2(True), b.law.change_accel_m_s2(False)
            which, law, acc, other = (k - 1, a.law, acc_a, acc_b) if acc_a > acc_b else (k, b.law, acc_b, acc_a)
            if acc <= other * (1.0 + 1e-3):
                continue
            at_end = which == k - 1
            r = (law.r1_s if at_end else law.r0_s) * acc / other
            ramps = (law.r0_s, r) if at_end else (r, law.r1_s)
            new = StrokeLaw.make(law.duration_s, law.length_m, law.start, law.end, law.v_in_m_s, law.v_out_m_s, ramps)
            p = out[which]
            out[which] = _Piece(p.note, p.index, p.string, p.u_start, p.u_end, p.t0_s, p.t1_s, new)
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
    # the arm starts where lowering left it, which may be a little off the first pose (a rest's
    # reseat at the note before's force: 1-2 mrad, 6x the jerk cap as a step); the offset fades out
    # over the first stroke's ramp from rest
    x = np.clip((t_s - t_s[0]) / max(pieces[0].law.r0_s, START_FADE_MIN_S), 0.0, 1.0)
    q += np.outer(1.0 - x * x * x * (10.0 + x * (-15.0 + 6.0 * x)), q_start - q[0])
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
    frac = limit_fractions(traj, rig)
    worst_seg = int(np.argmax(frac.max(axis=1)))
    return Built(traj, *(float(x) for x in frac.max(axis=0)),
                 _note_at(pieces, (int(traj.knot_ticks[worst_seg]) + traj.start_tick - start_tick) * period),
                 marks[len(inside):], frac)


def limit_fractions(traj: Trajectory, rig) -> np.ndarray:
    """(segments, 3): each segment's peak joint speed, acceleration and jerk over the joint's limit,
    the worst joint's, from what compiler.checks judges the trajectory by: the exact peaks, and the
    speeds and accelerations the controller is commanded following it (legato.replay)."""
    period, lim = rig.limits.control_period_s, rig.limits
    ext = quintic_extrema(traj.coefficients(period), np.diff(traj.knot_ticks) * period)
    qd_cmd, qdd_cmd = segment_peaks(traj, period)
    return np.stack([(np.maximum(ext.qd_peak, qd_cmd) / lim.joint_speed_max_rad_s).max(axis=1),
                     (np.maximum(ext.qdd_peak, qdd_cmd) / lim.joint_accel_max_rad_s2).max(axis=1),
                     (ext.jerk_peak / lim.joint_jerk_max_rad_s3).max(axis=1)], axis=1)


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
    return late_s + law.rest_start_time_to_s(min_speed_m_s)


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
    force, point = _playing(pieces, which, t_s, rolls, pl.bow_plan.force_n)
    if force is not None:  # a note without them plays the plan's
        for k, p in enumerate(pieces):
            sel = (which == k) & np.isnan(point)
            if sel.any():
                point[sel] = pl.bow_plan.coordinates(p.string, b[sel]).sounding_point_m
    out = np.empty((len(t_s), 4, 4))
    rolled = np.zeros(len(t_s), dtype=bool)
    on_path = paths(rolls)  # a rock's rolls retrace their chain's first roll's path (compiler.legato.rocks)
    b = b + landing_offsets(pl.bow_plan, rolls, on_path, t_s, SOUNDING_LEAD_S, pl.rig.crossing.crossing_force_n,
                            lambda r: None if point is None else _roll_notes(pieces, r, pl)[1])
    for r in rolls:
        # the double stop where the arm is at the onset: the clock runs SOUNDING_LEAD_S ahead of it
        on, zero = r.span.start_s, r.span.start_s + SOUNDING_LEAD_S
        sel = (t_s > zero - r.roll.lead_s) & (t_s < zero + r.roll.trail_s)
        if sel.any():
            from compiler.roll import crossing_place, departure_place, roll_transforms
            path = on_path[r.before_note]
            own = roll_phase(r.roll, t_s[sel] - zero)
            own = np.where(t_s[sel] >= zero, np.maximum(own, 1e-12), np.minimum(own, 0.0))
            phase = path.sign * own
            # each side of the double stop at its own note's force and sounding point (the samples
            # between the clock's onset and the double stop are the next note's on the clock, not
            # the roll's: a jump there, where notes differ, costs 100x the acceleration cap)
            pn_from, _, pn_to, _ = _roll_notes(pieces, r, pl)
            _, sp_from, _, sp_to = _roll_notes(pieces, path.anchor, pl)
            if path.sign < 0:  # the notes on the path's sides
                pn_from, pn_to = pn_to, pn_from
            # the bow lightens to the crossing force at the double stop, from the notes' own forces
            note_force = np.where(phase <= 0.0, _hairpin_n(pn_from, t_s[sel], pl.bow_plan.force_n),
                                  _hairpin_n(pn_to, t_s[sel], pl.bow_plan.force_n))
            taper = roll_force(r.roll, own, note_force, pl.rig.crossing.crossing_force_n)
            sp = None if point is None else np.full(int(sel.sum()), sp_from)
            sp_to = None if point is None else np.full(int(sel.sum()), sp_to)
            # roll_transforms reads b on the string the phase is on; from the clock's onset on, the
            # strokes' b is of r's to_s: where that is not the phase's, mapped back (or the other way)
            bs, after = b[sel], t_s[sel] >= on
            on_to = after if path.sign > 0 else ~after  # b is of the path's to_s
            back, ahead = on_to & (phase <= 0.0), ~on_to & (phase > 0.0)
            for m, place in ((back, departure_place), (ahead, crossing_place)):
                if m.any():
                    bs[m] = place(pl.bow_plan, path.from_string, path.to_string, bs[m], force_n=taper[m],
                                  sounding_point_m=None if sp is None else sp[m])
            out[sel] = roll_transforms(pl.bow_plan, path.from_string, path.to_string, bs, phase, force_n=taper,
                                       sounding_point_m=sp, to_sounding_point_m=sp_to)
            rolled |= sel
    # rocks: between an alternation's two rolls the bow is held near the double stop
    for r_in, r_out in held_pairs(rolls):
        sel = (t_s >= r_in.span.start_s + SOUNDING_LEAD_S) & (t_s < r_out.span.start_s)
        if sel.any():
            path = on_path[r_in.before_note]
            _, sp_from, _, sp_to = _roll_notes(pieces, path.anchor, pl)
            f = np.full(int(sel.sum()), pl.bow_plan.force_n) if force is None else force[sel]
            out[sel] = held_transforms(pl.bow_plan, path, r_in, r_out, b[sel], t_s[sel],
                                       r_in.span.start_s + SOUNDING_LEAD_S, r_out.span.start_s + SOUNDING_LEAD_S,
                                       pl.rig.crossing.double_stop_tolerance_s, f, pl.rig.crossing.crossing_force_n,
                                       None if point is None else sp_from, None if point is None else sp_to)
            rolled |= sel
    for k, p in enumerate(pieces):
        sel = (which == k) & ~rolled
        if sel.any():
            extra = {} if force is None else {"force_n": force[sel], "sounding_point_m": point[sel]}
            out[sel] = pl.bow_plan.transforms(p.string, b[sel], **extra)
    return out


def _hairpin_n(pn: PerfNote, t_s: np.ndarray, plan_force_n: float) -> np.ndarray:
    """The note's force [N] at times t_s: from its playing's force_start_n to force_end_n across its
    sounding span (held outside it), as lowering seats it and its moves press; the plan's without playing."""
    p = pn.playing
    if p is None:
        return np.full(len(t_s), plan_force_n)
    return p.force_at(np.clip((np.asarray(t_s) - pn.sounding.start_s) / pn.sounding.duration_s, 0.0, 1.0))


def _roll_notes(pieces: list[_Piece], r: Transition, pl) -> tuple[PerfNote, float, PerfNote, float]:
    """(the note a roll leaves, its sounding point [m], the note it reaches, its sounding point): their
    `playing`'s, else the plan's where the roll leaves / lands."""
    out = []
    for index, s, end in ((r.before_note - 1, r.from_string, True), (r.before_note, r.to_string, False)):
        pn = next(p for p in pieces if p.note.note.index == index).note
        if pn.playing is not None:
            out += [pn, pn.playing.sounding_point_m]
        else:
            u = pn.u_end if end else pn.u_start
            out += [pn, float(pl.bow_plan.coordinates(s, np.array([u])).sounding_point_m[0])]
    return out[0], out[1], out[2], out[3]


def _playing(pieces: list[_Piece], which: np.ndarray, t_s: np.ndarray, rolls: list[Transition],
             plan_force_n: float) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Per sample at t_s, the force [N] (`_hairpin_n`) and sounding point [m] of its note's `playing`
    (the plan's force, and NaN for the point, where a note has none), or (None, None) where no note
    of the phrase has them. Where a note follows another on the same string at another force or
    sounding point (a dynamic's change), the two blend over NOTE_BLEND_S either side of the onset (at
    most NOTE_BLEND_SHARE of either note): a step there is a step of the pose (twinkle_bowed's f to
    subito p in a slur, 11 mm of sounding point: 39x the acceleration cap). A roll blends its own way
    (roll_transforms, roll_force)."""
    if all(p.note.playing is None for p in pieces):
        return None, None
    rolled = {r.before_note for r in rolls}
    point_of = np.array([np.nan if p.note.playing is None else p.note.playing.sounding_point_m for p in pieces])
    force, point = np.empty(len(t_s)), point_of[which]
    for k, p in enumerate(pieces):
        sel = which == k
        force[sel] = _hairpin_n(p.note, t_s[sel], plan_force_n)
    for k in range(1, len(pieces)):
        a, b = pieces[k - 1], pieces[k]
        if a.note is b.note:
            continue
        if b.note.note.index in rolled:
            continue
        half = min(NOTE_BLEND_S, NOTE_BLEND_SHARE * a.note.sounding.duration_s,
                   NOTE_BLEND_SHARE * b.note.sounding.duration_s)
        near = np.abs(t_s - b.t0_s) < half
        x = (t_s[near] - b.t0_s + half) / (2.0 * half)
        w = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
        fa, fb = _hairpin_n(a.note, t_s[near], plan_force_n), _hairpin_n(b.note, t_s[near], plan_force_n)
        force[near] = fa + (fb - fa) * w
        point[near] = point_of[k - 1] + (point_of[k] - point_of[k - 1]) * w
    return force, point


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
