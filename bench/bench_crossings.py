"""Crossing times on the reference rig: `.venv/bin/python bench/bench_crossings.py` prints, for
every ordered string pair with the bow at the frog (u = 0), the middle (0.5) and the tip (1),
the planned crossing time, its path's lower bound, their ratio, and the lift the clearance
needed. Figures, not assertions (README, "Crossings as fast as the arm allows")."""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from compiler.ir.common import String  # noqa: E402
from compiler.ir.performance import Transition, TransitionKind  # noqa: E402
from compiler.planning import Planner  # noqa: E402
from compiler.resources import default_target  # noqa: E402
from compiler.rig import load_rig  # noqa: E402

PAIRS = ((String.A, String.D), (String.D, String.A), (String.D, String.G), (String.G, String.D),
         (String.G, String.C), (String.C, String.G), (String.C, String.A), (String.A, String.C))
PLACES = (("frog", 0.0), ("middle", 0.5), ("tip", 1.0))


def main() -> None:
    rig = load_rig(default_target())
    worst, t0 = 0.0, time.perf_counter()
    print("| crossing | " + " | ".join(name for name, _ in PLACES) + " |")
    print("|---|" + "---|" * len(PLACES))
    for a, b in PAIRS:
        cells = []
        for _, u in PLACES:
            plan = Planner(rig, "default").transition(Transition(TransitionKind.CROSSING, a, b, u, u, 1))
            worst = max(worst, plan.duration_s / plan.lower_bound_s)
            cells.append(f"{plan.duration_s:.3f} / {plan.lower_bound_s:.3f} (lift {plan.lift_m * 1000:.0f} mm)")
        print(f"| {a.value}->{b.value} | " + " | ".join(cells) + " |")
    print(f"\nworst time / bound: {worst:.3f}; {time.perf_counter() - t0:.1f} s for {len(PAIRS) * len(PLACES)} "
          f"fresh searches")


if __name__ == "__main__":
    main()
