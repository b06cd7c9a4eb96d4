"""Rolls through the double stop (compiler/roll.py) on a synthetic cello of known geometry and on the shipped rig."""
from pathlib import Path

import numpy as np
import pytest

from compiler.bow_plan import BowPlan
from compiler.bow_state import readonly
from compiler.contact_force import ContactModel
from compiler.ir.common import String
from compiler.rig import load_rig
import compiler.roll as roll_module
from compiler.roll import ROCK_CLEARANCE_M, crossing_place, double_stop_band, rock_phases, roll_transforms
from tests.contact.test_bow_state import SPACING_M, STEP_RAD, synthetic_cello

ROOT = Path(__file__).resolve().parents[2]
PAIRS = [(String.A, String.D), (String.D, String.G), (String.G, String.C),
         (String.D, String.A), (String.G, String.D), (String.C, String.G)]
# Each string its own calibration (hair places of the taught frog and tip, m from the hair's frog end).
HAIR_PLACE_M = [[0.040, 0.560], [0.050, 0.550], [0.060, 0.535], [0.070, 0.530]]


def synthetic_plan(converge_m=0.0, gauge_m=None, turned=True) -> BowPlan:
    """A BowPlan on the synthetic cello; `turned`: the taught skew, tilt and inclination vary along the bow."""
    bow = synthetic_cello(converge_m=converge_m) if gauge_m is None else synthetic_cello(gauge_m, converge_m)
    zeros = np.zeros((4, 2))
    skew = np.array([[2.0, -1.0], [1.0, -2.0], [0.0, 3.0], [-1.5, 1.0]]) if turned else zeros
    tilt = np.array([[1.0, -2.0], [0.5, 1.5], [-1.0, 1.0], [2.0, 0.0]]) if turned else zeros
    inclination = np.array([[-3.0, 2.0], [-1.0, 1.5], [0.5, -2.0], [2.0, -1.0]]) if turned else zeros
    sounding = np.array([[0.055, 0.070], [0.060, 0.075], [0.065, 0.080], [0.070, 0.085]])
    contact = ContactModel.default()
    return BowPlan(bow, contact, contact.default_force_n, readonly(HAIR_PLACE_M), readonly(sounding),
                   readonly(skew), readonly(tilt), readonly(inclination), readonly(np.zeros((4, 3))))


@pytest.fixture(scope="module")
def shipped_plan():
    return BowPlan.from_rig(load_rig(ROOT / "targets" / "ur5e_cello.yaml"))


@pytest.fixture(scope="module", params=["synthetic", "converging", "shipped"])
def plan(request, shipped_plan):
    if request.param == "shipped":
        return shipped_plan
    return synthetic_plan(converge_m=0.004 if request.param == "converging" else 0.0)


def test_crossing_place_on_parallel_equal_strings_is_the_spacing():
    """Equal strings on an arc, the hair unskewed: the double stop's hair crosses the strings a chord
    apart along itself (times the cosine of its roll off the chord), toward A from the frog end."""
    plan = synthetic_plan(gauge_m=np.full(4, 1.2e-3), turned=False)
    b = np.linspace(0.0, 1.0, 21)
    for from_s, to_s in PAIRS:
        k, j = from_s.order, to_s.order
        u_from = plan.coordinates(from_s, b).hair_place_m
        T = roll_transforms(plan, from_s, to_s, b, 0.0)
        st = plan.bow.state(T)
        roll_off_chord = np.radians(np.abs(st.inclination_deg[:, k])) - STEP_RAD / 2
        assert np.all(np.abs(np.degrees(roll_off_chord)) < 1.5)  # it is a double stop's roll
        u_to = u_from + np.sign(k - j) * SPACING_M * np.cos(roll_off_chord)
        assert np.allclose(st.hair_place_m[:, j], u_to, atol=1e-9, rtol=0)
        want = (u_to - HAIR_PLACE_M[j][0]) / (HAIR_PLACE_M[j][1] - HAIR_PLACE_M[j][0])
        got = crossing_place(plan, from_s, to_s, b)
        on_bow = (want >= 0) & (want <= 1)
        assert np.allclose(got[on_bow], want[on_bow], atol=1e-9, rtol=0)
        assert np.all(np.isnan(got[~on_bow])) and (~on_bow).any()  # some land off the bow: NaN


def test_crossing_place_on_the_shipped_rig(shipped_plan):
    """The figures the legato pass plans with: D->A at mid-bow lands at 0.559, at the tip off the bow."""
    got = crossing_place(shipped_plan, String.D, String.A, [0.5, 1.0])
    assert got[0] == pytest.approx(0.5588, abs=5e-4) and np.isnan(got[1])
    assert np.isnan(crossing_place(shipped_plan, String.G, String.C, 1.0)).all()


def test_the_roll_ends_on_the_plan_and_is_continuous_at_the_double_stop(plan):
    b = np.linspace(0.1, 0.9, 9)
    for from_s, to_s in PAIRS:
        np.testing.assert_allclose(roll_transforms(plan, from_s, to_s, b, -1.0), plan.transforms(from_s, b), atol=1e-12)
        b_to = crossing_place(plan, from_s, to_s, b)
        on = ~np.isnan(b_to)
        assert on.sum() >= 5
        np.testing.assert_allclose(roll_transforms(plan, from_s, to_s, b_to[on], 1.0), plan.transforms(to_s, b_to[on]),
                                   atol=1e-12)
        at_zero = roll_transforms(plan, from_s, to_s, b[on], 0.0)
        just_after = roll_transforms(plan, from_s, to_s, b_to[on], 1e-12)
        assert np.abs(at_zero[:, :3, 3] - just_after[:, :3, 3]).max() < 1e-6  # m: to microns
        assert np.abs(at_zero[:, :3, :3] - just_after[:, :3, :3]).max() < 1e-6  # rad


def _roll(plan, from_s, to_s, b, phases):
    """The still bow's roll at bow fraction b of from_s (landing on its unclipped crossing place)."""
    b_to = crossing_place(plan, from_s, to_s, b)
    return roll_transforms(plan, from_s, to_s, np.where(phases <= 0, b, b_to), phases)


@pytest.mark.parametrize("b", [0.15, 0.5, 0.8])
def test_contact_follows_the_hair_through_the_roll(plan, b):
    """Along the whole roll the hair presses the string it is on by what the force needs where it meets
    it (within the rig's penetration tolerance); the deflection-shared contact presses only from_s before
    the double-stop band, both inside it, only to_s after it; the other strings never."""
    phases = np.linspace(-1.0, 1.0, 401)
    tol = plan.contact.penetration_tolerance_m
    for from_s, to_s in PAIRS:
        k, j = from_s.order, to_s.order
        if np.isnan(crossing_place(plan, from_s, to_s, b)).any():
            continue
        T = _roll(plan, from_s, to_s, b, phases)
        st = plan.bow.state(T)
        on = np.where(phases <= 0, k, j)
        rows = np.arange(len(phases))
        need = np.empty(len(phases))
        for s in (k, j):
            m = on == s
            need[m] = plan.penetration_at(s, st.hair_place_m[m, s], st.sounding_point_m[m, s])
        assert np.abs(st.penetration_m[rows, on] - need).max() <= tol
        assert st.on_hair[rows, on].all() and st.on_string[rows, on].all()

        pressed = plan.contact.contact(st, plan.bow.hair_length_m).force_n > 0
        lo, hi = double_stop_band(plan, from_s, to_s, b)
        assert -1.0 < lo[0] < 0.0 < hi[0] < 1.0
        clear = np.abs(phases - lo[0]) > 1e-6
        clear &= np.abs(phases - hi[0]) > 1e-6
        inside = (phases >= lo[0]) & (phases <= hi[0])
        others = [x for x in range(4) if x not in (k, j)]
        assert not pressed[:, others].any()
        assert np.array_equal(pressed[clear, k], (phases <= hi[0])[clear])
        assert np.array_equal(pressed[clear, j], (phases >= lo[0])[clear])
        assert np.array_equal((pressed[:, k] & pressed[:, j])[clear], inside[clear])


def test_the_band_is_bisected_to_its_edge(shipped_plan):
    """A micro-phase inside each edge both strings are pressed, a micro-phase outside one is not."""
    for from_s, to_s in PAIRS:
        for b in (0.1, 0.5, 0.9):
            b_to = crossing_place(shipped_plan, from_s, to_s, b)[0]
            if np.isnan(b_to):
                continue
            lo, hi = (e[0] for e in double_stop_band(shipped_plan, from_s, to_s, b))
            phases = np.array([lo - 1e-6, lo + 1e-6, hi - 1e-6, hi + 1e-6])
            T = roll_transforms(shipped_plan, from_s, to_s, np.where(phases <= 0, b, b_to), phases)
            force = shipped_plan.contact.contact(shipped_plan.bow.state(T), shipped_plan.bow.hair_length_m).force_n
            both = (force[:, from_s.order] > 0) & (force[:, to_s.order] > 0)
            assert both.tolist() == [False, True, True, False], (from_s, to_s, b)


def test_a_lighter_force_narrows_the_band(plan):
    b = np.array([0.2, 0.5, 0.8])
    for from_s, to_s in PAIRS:
        lo, hi = double_stop_band(plan, from_s, to_s, b)
        lo_light, hi_light = double_stop_band(plan, from_s, to_s, b, force_n=0.8)
        assert np.all(lo < lo_light) and np.all(hi_light < hi)


def test_a_per_call_force_sets_the_penetration_on_both_sides(plan):
    b = np.array([0.3, 0.6])
    force = np.array([0.8, 2.5])
    for from_s, to_s in PAIRS:
        k, j = from_s.order, to_s.order
        b_to = crossing_place(plan, from_s, to_s, b, force_n=force)
        for phase, s, bb in ((-0.5, k, b), (0.0, k, b), (0.5, j, b_to), (1.0, j, b_to)):
            st = plan.bow.state(roll_transforms(plan, from_s, to_s, bb, phase, force_n=force))
            need = plan.penetration_at(s, st.hair_place_m[:, s], st.sounding_point_m[:, s], force)
            assert np.allclose(st.penetration_m[:, s], need, atol=1e-9, rtol=0)
        # At the double stop the rigid hair presses to_s as its force needs too.
        st = plan.bow.state(roll_transforms(plan, from_s, to_s, b, 0.0, force_n=force))
        need = plan.penetration_at(j, st.hair_place_m[:, j], st.sounding_point_m[:, j], force)
        assert np.allclose(st.penetration_m[:, j], need, atol=1e-9, rtol=0)


def test_a_sample_is_its_own_batch(shipped_plan):
    """Scalar = batch of one, and a sample's pose does not depend on the others in its batch."""
    b = np.array([0.05, 0.3, 0.5, 0.7, 0.95])
    phase = np.array([-1.0, -0.3, 0.0, 0.4, 1.0])
    batch = roll_transforms(shipped_plan, String.G, String.D, b, phase)
    for i in range(len(b)):
        alone = roll_transforms(shipped_plan, String.G, String.D, float(b[i]), float(phase[i]))
        assert alone.shape == (1, 4, 4)
        assert np.array_equal(alone[0], batch[i])


def test_bad_requests():
    plan = synthetic_plan()
    with pytest.raises(ValueError, match="adjacent"):
        roll_transforms(plan, String.A, String.G, 0.5, 0.0)
    with pytest.raises(ValueError, match="adjacent"):
        crossing_place(plan, String.C, String.C, 0.5)
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        roll_transforms(plan, String.A, String.D, 0.5, 1.5)


def test_the_pivot_is_blended_so_the_path_has_no_corner(shipped_plan, monkeypatch):
    """The hair pivots on from_s, then on to_s: unblended the roll turns a corner at the double stop,
    blended its tangent is continuous through it."""
    h = 1e-5

    def tangent_jump(from_s, to_s):
        b = 0.5
        b_to = crossing_place(shipped_plan, from_s, to_s, b)[0]
        phases = np.array([-5 * h, -3 * h, 3 * h, 5 * h])
        T = roll_transforms(shipped_plan, from_s, to_s, np.where(phases <= 0, b, b_to), phases)
        before, after = (T[1] - T[0]) / (2 * h), (T[3] - T[2]) / (2 * h)
        return np.abs(after - before).max() / np.abs(before).max()

    blended = [tangent_jump(f, t) for f, t in PAIRS]
    monkeypatch.setattr(roll_module, "CORNER_PHASE", 1e-9)
    cornered = [tangent_jump(f, t) for f, t in PAIRS]
    # unblended, the pivot's corner alone (the other coordinates leave the double stop with zero
    # slope): the tangent turns by 1.2-11 % on the shipped rig
    assert max(blended) < 1e-3 and min(cornered) > 0.01, (blended, cornered)


def test_a_rock_clears_the_other_string_by_the_clearance(plan):
    """At the rock's phases the hair presses only the string it is on and keeps the other one the
    clearance clear once everything has deflected (a micro-phase nearer the double stop it does not);
    they lie outside the double-stop band, and a lighter force needs less rocking."""
    for from_s, to_s in PAIRS:
        k, j = from_s.order, to_s.order
        for b in (0.2, 0.5, 0.8):
            b_to = crossing_place(plan, from_s, to_s, b)[0]
            if np.isnan(b_to):
                continue
            lo, hi = (e[0] for e in double_stop_band(plan, from_s, to_s, b))
            on_from, on_to = (e[0] for e in rock_phases(plan, from_s, to_s, b))
            assert -1.0 < on_from < lo and hi < on_to < 1.0
            phases = np.array([on_from, on_from + 1e-6, on_to, on_to - 1e-6])
            T = roll_transforms(plan, from_s, to_s, np.where(phases <= 0, b, b_to), phases)
            c = plan.contact.contact(plan.bow.state(T), plan.bow.hair_length_m)
            assert (c.force_n > 0).tolist() == [[x == s for x in range(4)] for s in (k, k, j, j)]
            gap_other = c.deflected_gap_m[[0, 1, 2, 3], [j, j, k, k]]
            # rock_phases bisects on the still bow at its landing, roll_transforms lands by Newton
            # steps (1e-12 of the bow): the gaps differ by 1e-16 m
            rounding_m = 1e-15
            assert gap_other[0] >= ROCK_CLEARANCE_M - rounding_m and gap_other[2] >= ROCK_CLEARANCE_M - rounding_m
            assert gap_other[1] < ROCK_CLEARANCE_M and gap_other[3] < ROCK_CLEARANCE_M
            light_from, light_to = (e[0] for e in rock_phases(plan, from_s, to_s, b, force_n=0.8))
            assert on_from < light_from and light_to < on_to


def test_notes_at_different_sounding_points_roll_without_a_jump(plan):
    """The string left keeps its note's sounding point up to the double stop and the string reached
    goes to its own note's: continuous at 0 (as one point), on the new note's plan at +1, and the hair
    presses the string it is on by what the force needs where it meets it, all the way."""
    b = np.linspace(0.2, 0.8, 4)
    sp_from, sp_to = 0.078, 0.066  # m from the bridge: twinkle_bowed's p note on A, then mf on D
    phases = np.linspace(-1.0, 1.0, 201)
    tol = plan.contact.penetration_tolerance_m
    for from_s, to_s in PAIRS:
        b_to = crossing_place(plan, from_s, to_s, b, sounding_point_m=sp_from)
        on = ~np.isnan(b_to)
        if not on.any():
            continue
        args = dict(sounding_point_m=sp_from, to_sounding_point_m=sp_to)
        at_zero = roll_transforms(plan, from_s, to_s, b[on], 0.0, **args)
        just_after = roll_transforms(plan, from_s, to_s, b_to[on], 1e-12, **args)
        assert np.abs(at_zero[:, :3, 3] - just_after[:, :3, 3]).max() < 1e-6  # m
        assert np.abs(at_zero[:, :3, :3] - just_after[:, :3, :3]).max() < 1e-6  # rad
        end = roll_transforms(plan, from_s, to_s, b_to[on], 1.0, **args)
        np.testing.assert_allclose(end, plan.transforms(to_s, b_to[on], sounding_point_m=np.full(on.sum(), sp_to)),
                                   atol=1e-12)
        u = b[on][0]
        T = roll_transforms(plan, from_s, to_s, np.where(phases <= 0, u, b_to[on][0]), phases, **args)
        st = plan.bow.state(T)
        k, j = from_s.order, to_s.order
        side = np.where(phases <= 0, k, j)
        rows = np.arange(len(phases))
        need = np.array([plan.penetration_at(s, st.hair_place_m[i:i + 1, s], st.sounding_point_m[i:i + 1, s])[0]
                         for i, s in enumerate(side)])
        assert np.abs(st.penetration_m[rows, side] - need).max() <= tol
        # the left note's point, but for microns in the pivot's blend
        left = st.sounding_point_m[phases <= 0, k] - sp_from
        assert np.abs(left[phases[phases <= 0] < -roll_module.CORNER_PHASE]).max() < 1e-9
        assert np.abs(left).max() < 1e-5
