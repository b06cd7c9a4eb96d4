"""A valid score always compiles: a stroke too fast for the arm's joint limits is shortened by the
sizing pass or lengthened by the timing pass (a late note, reported), never refused."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from compiler.checks import _line_derivs, stroke_line_bound, stroke_min_durations_s, stroke_profiles
from compiler.cli import main
from compiler.ir.common import String
from compiler.planning import PLAN_MARGIN, Planner

ROOT = Path(__file__).resolve().parents[2]
TWINKLE = ROOT / "scores" / "twinkle.mid"


@pytest.fixture(scope="module")
def planner(rig):
    return Planner(rig, "default")


def test_twinkle_with_strict_alternation_compiles(tmp_path, capsys):
    """`d u` x21 left note 26 150 ms for a stroke that needed 19.1 rad/s^2 (max 15): refused before."""
    bowings = tmp_path / "alternate.bowings"
    bowings.write_text("d u " * 21 + "\n")
    out, rep = tmp_path / "t.script", tmp_path / "r.json"
    assert main([str(TWINKLE), "-o", str(out), "--bowings", str(bowings), "--report", str(rep), "-q"]) == 0
    r = json.loads(rep.read_text())
    # since the dynamics pass mf strokes are 0.15 m/s x their time: none is too fast for the arm
    # here any more; a note that could not be drawn in its time would be said to be lengthened
    # (its place named), and lateness is reported
    lengthened = [d for d in r["diagnostics"] if d["code"] == "stroke-lengthened"]
    assert all(d["note"] is not None for d in lengthened)
    assert r["late_notes"] == sum(d["code"] == "late" for d in r["diagnostics"])


@pytest.mark.parametrize("s", list(String))
def test_min_duration_is_the_checks_own_bound(planner, s):
    """At its min duration a stroke, lowered to its equal moves of equal time, is within the limits
    x margin by the peaks along the bow curve; 5 % faster it is not (so the bound is tight and the
    check can fail)."""
    rng = np.random.default_rng(7)
    u0 = rng.uniform(0.0, 1.0, 40)
    u1 = np.clip(u0 + rng.choice([-1, 1], 40) * rng.uniform(0.005, 0.6, 40), 0.0, 1.0)
    # and whole bows both ways: on the refitted rig's D string only these are split
    u0, u1 = np.append(u0, [0.0, 1.0]), np.append(u1, [1.0, 0.0])
    T = stroke_min_durations_s(planner, s, u0, u1)
    lim = planner.rig.limits
    d = _line_derivs(planner, s)
    dist = np.abs(u1 - u0) * d.length_m
    k = planner.stroke_pieces(s, u0, u1)
    assert k.max() >= 2  # some strokes are split
    owner = np.repeat(np.arange(len(u0)), k)
    f = np.concatenate([np.arange(n + 1) / n for n in k])
    a = np.concatenate([u0[i] + np.arange(n) / n * (u1[i] - u0[i]) for i, n in enumerate(k)])
    b = np.concatenate([u0[i] + np.arange(1, n + 1) / n * (u1[i] - u0[i]) for i, n in enumerate(k)])
    assert len(f) == len(a) + len(k)

    def worst(T):
        prof = stroke_profiles(dist[owner] / k[owner], T[owner] / k[owner])
        qd, qdd = d.stroke_peaks(a, b, prof)
        w = np.maximum.reduce([(qd / lim.joint_speed_max_rad_s).max(axis=1),
                               (qdd / lim.joint_accel_max_rad_s2).max(axis=1),
                               prof.cruise_speed[:, 0] / lim.tcp_speed_max_m_s])
        out = np.zeros(len(u0))
        np.maximum.at(out, owner, w)
        return out

    assert np.all(worst(T) <= PLAN_MARGIN * (1 + 1e-6))
    assert np.all(worst(T * 0.95) > PLAN_MARGIN)
    # the sizing pass's screen is an upper bound of the same peaks
    for j in range(len(u0)):
        assert stroke_line_bound(planner, s, dist[j], T[j], pieces=int(k[j])) >= 1.0 - 1e-6
