"""Rocks (compiler/legato/rocks.py): an alternation X, M, X on a synthetic cello of known geometry and on the
shipped rig."""
import numpy as np
import pytest

from compiler.ir.common import ScoreSeconds, String
from compiler.ir.performance import Span, Transition, TransitionKind
from compiler.legato.rocks import (RockEnds, alternations, held_pairs, held_phase, held_transforms, landing_offsets,
                                   paths, plan_rock, plan_rolls, turns)
from compiler.legato.rolls import RollGeometry, plan_roll, roll_force, roll_phase, roll_room_s
from compiler.roll import ROCK_CLEARANCE_M, crossing_place, roll_transforms
from tests.roll.test_roll import shipped_plan, synthetic_plan  # noqa: F401 (a fixture)

TOLERANCE_S = 0.01
CROSSING_FORCE_N = 0.3
NOTE_S = 0.25  # Perpetual Motion's eighths at 120 bpm
CONTACT_M = 0.0003  # the issue's: contact kept within 0.3 mm


def _alternation(plan, x: String, m: String, b_x: float):
    """The rolls X -> M at 0 and M -> X at NOTE_S as timing plans them (`plan_rolls`), the bow still at b_x
    on X and at the landing on M."""
    b_m = float(crossing_place(plan, x, m, [b_x], force_n=CROSSING_FORCE_N)[0])
    # the note after the roll back starts where the roll back's own path lands (as stroke sizing puts it)
    b_back = float(crossing_place(plan, m, x, [b_m], force_n=CROSSING_FORCE_N)[0])
    items = [None, Transition(TransitionKind.ROLL, x, m, b_x, b_m, 1), None,
             Transition(TransitionKind.ROLL, m, x, b_m, b_back, 2), None]  # notes only take their places here
    for j, onset in ((1, 0.0), (3, NOTE_S)):
        items[j] = items[j].timed(Span(ScoreSeconds(onset), ScoreSeconds(onset)), None)
    rooms = {1: (roll_room_s(NOTE_S, False), roll_room_s(NOTE_S, True)),
             3: (roll_room_s(NOTE_S, True), roll_room_s(NOTE_S, False))}
    plan_rolls(RollGeometry(plan, CROSSING_FORCE_N), items, [0, 2, 4], [(1, 0), (3, 1)], TOLERANCE_S, rooms)
    return items[1], items[3], b_m


def _timeline(plan, r_in, r_out, b_x, b_m, t):
    """The alternation's poses at times t, all on the roll in's path (`paths`): the roll in from X, held
    on M, the roll out back onto X."""
    path = paths([r_in, r_out])[r_out.before_note]
    assert (path.from_string, path.to_string, path.sign) == (r_in.from_string, r_in.to_string, -1.0)
    f = plan.force_n
    T = np.empty((len(t), 4, 4))
    before, after = t <= 0.0, t >= NOTE_S
    held = ~before & ~after
    ph = roll_phase(r_in.roll, t[before])
    T[before] = roll_transforms(plan, r_in.from_string, r_in.to_string, b_x, ph,
                                force_n=roll_force(r_in.roll, ph, np.full(len(ph), f), CROSSING_FORCE_N))
    T[held] = held_transforms(plan, path, r_in, r_out, np.full(held.sum(), b_m), t[held], 0.0, NOTE_S, TOLERANCE_S,
                              np.full(held.sum(), f), CROSSING_FORCE_N, None, None)
    ph = np.maximum(roll_phase(r_out.roll, t[after] - NOTE_S), 1e-12)
    # the strokes' place after the roll back (its own landing), moved to where the path lands and back
    b_after = r_out.u_to + landing_offsets(plan, [r_in, r_out], {1: paths([r_in, r_out])[1], 2: path}, t[after], 0.0,
                                           CROSSING_FORCE_N, lambda r: None)
    T[after] = roll_transforms(plan, r_in.from_string, r_in.to_string, b_after, -ph,
                               force_n=roll_force(r_out.roll, ph, np.full(len(ph), f), CROSSING_FORCE_N))
    return T


@pytest.mark.parametrize("which", ["synthetic", "shipped"])
@pytest.mark.parametrize("pair", [(String.D, String.A), (String.A, String.D), (String.G, String.D),
                                  (String.C, String.G)])
def test_an_alternation_rocks_in_contact_touching_the_other_string_only_inside_the_tolerance(which, pair, shipped_plan):
    """X, M, X at 0.25 s a note: both rolls end short of M's planned inclination (a rock), the hair presses
    the string each moment's note is on within 0.3 mm of what its force needs, both strings only within
    the tolerance of each onset, never another string, and M's neighbour X stays the clearance clear
    while both rolls rest at their ends."""
    plan = shipped_plan if which == "shipped" else synthetic_plan()
    x, m = pair
    r_in, r_out, b_m = _alternation(plan, x, m, 0.5)
    assert r_in.roll.phase_to < 1.0 and r_out.roll.phase_from > -1.0  # rocks, not rolls
    assert held_pairs([r_in, r_out]) == [(r_in, r_out)] and turns(r_in, r_out)  # a lone note turns about
    t = np.arange(-r_in.roll.lead_s, NOTE_S + r_out.roll.trail_s, 0.0005)
    T = _timeline(plan, r_in, r_out, 0.5, b_m, t)
    # no step: the roll back's own landing differs from the path's and the bow moves from one to the other
    # (a 0.1 mm step between two samples would be 400 m/s^2 here; the rock itself reaches about 10)
    assert np.linalg.norm(np.diff(T[:, :3, 3], 2, axis=0), axis=1).max() / 0.0005 ** 2 < 50.0
    st = plan.bow.state(T)
    c = plan.contact.contact(st, plan.bow.hair_length_m)
    pressed = c.force_n > 0.0
    k, j = x.order, m.order
    on = np.where((t > 0.0) & (t < NOTE_S), j, k)
    rows = np.arange(len(t))
    # what the force needs where the hair meets the string it is on: the rolls taper it toward the crossing
    # force about each double stop, the held note as `held_phase` does
    note = np.full(len(t), plan.force_n)
    force = np.where(t <= 0.0, roll_force(r_in.roll, roll_phase(r_in.roll, t), note, CROSSING_FORCE_N),
                     roll_force(r_out.roll, np.maximum(roll_phase(r_out.roll, t - NOTE_S), 1e-12), note,
                                CROSSING_FORCE_N))
    held = (t > 0.0) & (t < NOTE_S)
    force[held] = held_phase(r_in, r_out, t[held], 0.0, NOTE_S, TOLERANCE_S, note[held], CROSSING_FORCE_N)[1]
    for s in (k, j):
        sel = on == s
        need = plan.penetration_at(s, st.hair_place_m[sel, s], st.sounding_point_m[sel, s], force[sel])
        assert np.abs(st.penetration_m[sel, s] - need).max() <= CONTACT_M
        assert st.on_hair[sel, s].all() and st.on_string[sel, s].all()
    near = (np.abs(t) <= TOLERANCE_S) | (np.abs(t - NOTE_S) <= TOLERANCE_S)
    assert pressed[rows, on].all()  # never off the string it is on
    assert not (pressed[:, k] & pressed[:, j])[~near].any()  # both only within the tolerance of an onset
    assert (pressed[:, k] & pressed[:, j])[near].any()  # it does pass the double stop
    others = [s for s in range(4) if s not in (k, j)]
    assert not pressed[:, others].any()
    resting = (t >= r_in.roll.trail_s) & (t <= NOTE_S - r_out.roll.lead_s)
    assert resting.sum() > 10 and c.deflected_gap_m[resting, k].min() >= ROCK_CLEARANCE_M - 1e-9


def test_a_rock_stops_short_where_a_full_roll_would_need_a_faster_rate():
    """A lone note between two rolls: the full roll must cover the whole phase in 0.45 of the note, the rock
    only its reach at the rate the tolerance needs; a note with the room for a full roll keeps it."""
    band, ends = (-0.07, 0.07), RockEnds(False, True, 1.0, 0.45)
    lone, shared = roll_room_s(NOTE_S, False), roll_room_s(NOTE_S, True)  # the note left, the note reached
    full, rock = plan_roll(band, TOLERANCE_S, lone, shared), plan_rock(band, TOLERANCE_S, lone, shared, ends)
    assert rock.phase_to < 0.9 and rock.speed_per_s < 0.6 * full.speed_per_s
    assert rock.phase_to >= 0.45 and rock.trail_s <= shared * 1.001 and rock.lead_s <= lone * 1.001
    slow = plan_rock(band, TOLERANCE_S, 1.0, 1.0, ends)
    assert slow.phase_to == 1.0 and slow == plan_roll(band, TOLERANCE_S, 1.0, 1.0)


def test_alternations_are_rolls_back_to_the_string_left_with_no_lift_or_rest_between():
    from compiler.ir.performance import PerfRest

    def roll(a, b, n):
        return Transition(TransitionKind.ROLL, a, b, 0.5, 0.5, n)

    class _Note:  # only positions matter to alternations()
        pass

    d, a_, g = String.D, String.A, String.G
    # notes 0 D, 1 A, 2 A, 3 D, 4 G, 5 D
    items = [_Note(), roll(d, a_, 1), _Note(), _Note(), roll(a_, d, 3), _Note(), roll(d, g, 4), _Note(),
             roll(g, d, 5), _Note()]
    note_pos = [0, 2, 3, 5, 7, 9]
    found = [(1, 0), (4, 2), (6, 3), (8, 4)]
    assert alternations(items, note_pos, found) == {1: (False, True), 4: (True, False), 6: (False, True),
                                                    8: (True, False)}
    items.insert(3, PerfRest.__new__(PerfRest))  # a rest inside A's run ends the alternation
    note_pos = [0, 2, 4, 6, 8, 10]
    found = [(1, 0), (5, 2), (7, 3), (9, 4)]
    assert alternations(items, note_pos, found)[1] == (False, False)
