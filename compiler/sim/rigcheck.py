"""`cellocc rig check`: how well the stored `cello:` section fits the taught waypoints.

Residuals come from the stored geometry (what verify and the compiler use);
the bow axis per string and the spacing come from a fresh fit of the same
rig, which also shows whether the stored section is stale.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from compiler.kinematics.pose import interpolate_pose, matrix_to_pose, pose_to_matrix
from compiler.sim.cello_geometry import STRING_NAMES, CelloGeometry
from compiler.sim.rigfit import RigFit, fit_rig, waypoints_from_rig

# The acceptance property of a fit: at each taught waypoint the hair touches
# its string within this [m] and clears every other string by at least that [m].
CONTACT_TOLERANCE_M = 0.001
NEIGHBOUR_CLEARANCE_M = 0.002
# Samples along each taught frog->tip line for the line deviation.
LINE_SAMPLES = 21


@dataclass(frozen=True, slots=True)
class RigCheck:
    """distances_m (8, 4): hair to each string at the waypoints A frog, A tip, ..., C tip (stored geometry).
    line_deviation_m (4,): largest |hair - own string| along each taught line. fit: a fresh fit."""

    distances_m: NDArray[np.float64]
    line_deviation_m: NDArray[np.float64]
    fit: RigFit

    @property
    def contact_residual_m(self) -> NDArray[np.float64]:
        own = np.repeat(np.arange(4), 2)
        return self.distances_m[np.arange(8), own]

    @property
    def neighbour_clearance_m(self) -> NDArray[np.float64]:
        own = np.repeat(np.arange(4), 2)
        others = np.where(np.arange(4)[None, :] == own[:, None], np.inf, self.distances_m)
        return others.min(axis=1)

    @property
    def ok(self) -> bool:
        return bool(np.all(np.abs(self.contact_residual_m) <= CONTACT_TOLERANCE_M)
                    and np.all(self.neighbour_clearance_m >= NEIGHBOUR_CLEARANCE_M))


def check_rig(rig: Mapping[str, Any]) -> RigCheck:
    """Measure the stored section against the waypoints (RigError if there is none) and refit."""
    geometry = CelloGeometry.from_rig_dict(rig)
    wps = waypoints_from_rig(dict(rig))
    T = np.array([wp.T_base_tcp for wp in wps])
    dev = []
    u = np.linspace(0.0, 1.0, LINE_SAMPLES)
    for k in range(4):
        poses = interpolate_pose(matrix_to_pose(T[2 * k]), matrix_to_pose(T[2 * k + 1]), u)
        dev.append(np.abs(geometry.hair_string_distances(pose_to_matrix(poses))[:, k]).max())
    return RigCheck(geometry.hair_string_distances(T), np.array(dev), fit_rig(dict(rig)))


def format_rig_check(check: RigCheck, rig_label: str) -> str:
    """The text `cellocc rig check` prints."""
    f = check.fit
    lines = [f"rig {rig_label}: stored cello geometry vs the eight taught waypoints"]
    lines.append("waypoint   contact [mm]   nearest other string [mm]")
    own = np.repeat(np.arange(4), 2)
    for w in range(8):
        s, end = STRING_NAMES[own[w]], ("frog", "tip")[w % 2]
        others = [j for j in range(4) if j != own[w]]
        j = min(others, key=lambda j: check.distances_m[w, j])
        lines.append(f"{s} {end:<4}     {check.contact_residual_m[w] * 1000:+7.3f}        "
                     f"{check.distances_m[w, j] * 1000:6.2f} ({STRING_NAMES[j]})")
    lines.append(f"largest contact residual {np.abs(check.contact_residual_m).max() * 1000:.3f} mm "
                 f"(needs <= {CONTACT_TOLERANCE_M * 1000:g}), smallest neighbour clearance "
                 f"{check.neighbour_clearance_m.min() * 1000:.2f} mm (needs >= {NEIGHBOUR_CLEARANCE_M * 1000:g})")
    dev = ", ".join(f"{s} {d * 1000:.1f}" for s, d in zip(STRING_NAMES, check.line_deviation_m))
    lines.append(f"along the taught frog->tip lines the hair is at most this far from its string [mm]: {dev}")
    lines.append("")
    lines.append("bow axis (frog->tip) in the tool frame, from each string's taught stroke:")
    for k, s in enumerate(STRING_NAMES):
        ax = f.axis_per_string_tcp[k]
        ang = np.degrees(np.arccos(np.clip(ax @ f.bow_axis_tcp, -1.0, 1.0)))
        lines.append(f"  {s}  [{ax[0]:+.4f}, {ax[1]:+.4f}, {ax[2]:+.4f}]  {ang:4.1f} deg from the fitted axis")
    a, n, h = f.bow_axis_tcp, f.hair_normal_tcp, f.hair_offset_tcp_m * 1000
    lines.append(f"  fitted [{a[0]:+.4f}, {a[1]:+.4f}, {a[2]:+.4f}], spread {f.axis_spread_deg:.1f} deg")
    lines.append(f"hair normal (toward the strings) [{n[0]:+.4f}, {n[1]:+.4f}, {n[2]:+.4f}], "
                 f"hair offset from the TCP [{h[0]:+.1f}, {h[1]:+.1f}, {h[2]:+.1f}] mm (tool frame)")
    sp = ", ".join(f"{a}-{b} {d * 1000:.1f}" for a, b, d in zip(STRING_NAMES, STRING_NAMES[1:], f.spacing_m))
    lines.append(f"string spacing at the bowing point [mm]: {sp}")
    lines.append(f"fit: {'ok' if check.ok else 'FAILS the contact/clearance property'}")
    return "\n".join(lines) + "\n"
