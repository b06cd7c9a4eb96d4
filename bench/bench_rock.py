"""Rocks on the shipped rig, estimated: `.venv/bin/python bench/bench_rock.py` prints, for three string pairs at
three places of the bow, a sinusoidal rock in the roll phase through the double stop (period two notes) on
the still bow's roll path: its amplitude (at least compiler.roll.rock_phases' 0.5 mm clearance, and enough
rate to cross the double-stop band within the tolerance), and its peak joint acceleration and speed against
the caps. Figures, not assertions (README, "Legato"). Nothing plans a rock yet."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from compiler.planning import Planner  # noqa: E402
from compiler.rig import load_rig  # noqa: E402
from compiler.resources import default_target  # noqa: E402
from compiler.ir.common import String  # noqa: E402
from compiler.roll import roll_transforms, crossing_place, double_stop_band, rock_phases  # noqa: E402
rig = load_rig(default_target()); pl = Planner(rig, "default"); plan = pl.bow_plan
f = rig.crossing.crossing_force_n
cap_a = rig.limits.joint_accel_max_rad_s2; cap_v = rig.limits.joint_speed_max_rad_s
tol = rig.crossing.double_stop_tolerance_s
for a, b_ in ((String.D, String.A), (String.D, String.G), (String.G, String.C)):
    for u in (0.1, 0.5, 0.9):
        land = crossing_place(plan, a, b_, [u], force_n=f)[0]
        if np.isnan(land): print(a.value, b_.value, u, "off the bow"); continue
        p0, p1 = rock_phases(plan, a, b_, [u], force_n=f)
        lo, hi = double_stop_band(plan, a, b_, [u], force_n=f)
        from scipy.interpolate import make_interp_spline
        ph = np.linspace(-0.95, 0.95, 381)
        T = roll_transforms(plan, a, b_, np.where(ph <= 0, u, land), ph, force_n=f)
        q = np.array(pl.model.ik_path(T, pl.model.ik_near(T[0], pl.q_ref(a))).q)
        sq = make_interp_spline(ph, q, k=5)
        for note_s in (0.25, 0.125):
            period = 2 * note_s; w = 2 * np.pi / period
            need = max(-lo[0], hi[0]) / (tol - 0.00025)  # phase/s through the band
            A = max(-p0[0], p1[0], need / w)
            if A > 0.95: print(f"{a.value}->{b_.value} u={u} note {note_s}: amplitude {A:.2f} > a roll"); continue
            t = np.linspace(-period / 2, period / 2, 4001)
            phase, rate, acc = A * np.sin(w * t), A * w * np.cos(w * t), -A * w * w * np.sin(w * t)
            qp, qpp = sq(phase, 1), sq(phase, 2)
            qd = qp * rate[:, None]; qdd = qpp * rate[:, None] ** 2 + qp * acc[:, None]
            cross = max(-lo[0], hi[0]) / (A * w)
            print(f"{a.value}->{b_.value} u={u}: rock phases {p0[0]:+.3f}..{p1[0]:+.3f} band {lo[0]:+.3f}..{hi[0]:+.3f}; "
                  f"note {note_s}s: amplitude {A:.2f} (clearance alone {max(-p0[0], p1[0]):.2f}), band edge at {cross*1000:.1f} ms; peak accel {np.max(np.abs(qdd) / cap_a):.0%}, "
                  f"speed {np.max(np.abs(qd) / cap_v):.0%}")
