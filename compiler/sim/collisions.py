"""Unwanted contacts along a joint trajectory, with MuJoCo only where something is close.

MuJoCo's collision pass (every geom has a margin of `COLLISION_MARGIN_M`)
reports each filtered pair closer than the margin with its distance. After
a check at sample k whose nearest pair is `gap` away, nothing can touch
until the geoms have moved `gap / 2` between them. How far each geom moves
per sample is bounded in numpy for the whole trajectory at once (its
bounding sphere's centre displacement plus radius times the change of its
body's rotation, from the DH chain), so the next check is the first sample
where the accumulated bound reaches `gap / 2`: every sample is covered, and
far from everything the checks are tens of samples apart.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from compiler.kinematics.ur_ik import UR5E_DH
from compiler.sim.scene import BODY_NAMES, COLLISION_MARGIN_M

# Below this gap [m] the checker simply checks every sample.
_MIN_STEP_GAP_M = 1e-4


@dataclass(frozen=True, slots=True)
class Contact:
    """One unwanted contact at sample `k`: the two bodies (geom names when named) and the depth [m]."""

    k: int
    what1: str
    what2: str
    depth_m: float


@dataclass(frozen=True, slots=True)
class CollisionScan:
    """Contacts found (one per pair and sample) and the number of samples MuJoCo checked."""

    contacts: tuple[Contact, ...]
    checks: int


def _dh_batch(theta: NDArray[np.float64], d: float, a: float, alpha: float) -> NDArray[np.float64]:
    """Rz(θ)·Tz(d)·Tx(a)·Rx(α) for angles (n,) -> (n, 4, 4)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    T = np.zeros(theta.shape + (4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 0, 2], T[:, 0, 3] = ct, -st * ca, st * sa, a * ct
    T[:, 1, 0], T[:, 1, 1], T[:, 1, 2], T[:, 1, 3] = st, ct * ca, -ct * sa, a * st
    T[:, 2, 1], T[:, 2, 2], T[:, 2, 3], T[:, 3, 3] = sa, ca, d, 1.0
    return T


def body_transforms(q_rad: NDArray[np.float64], T_flange_tcp: NDArray[np.float64]) -> NDArray[np.float64]:
    """World transforms (7, n, 4, 4) of the moving bodies shoulder..wrist_3 and the bow, for joints (n, 6).

    Body k (1..6) is DH frame k-1 turned by joint k, as in the scene; the bow is the TCP frame.
    """
    n = len(q_rad)
    out = np.empty((7, n, 4, 4))
    T = np.broadcast_to(np.eye(4), (n, 4, 4))
    for k in range(6):
        out[k] = T @ _dh_batch(q_rad[:, k], 0.0, 0.0, 0.0)  # Rz(q_k)
        T = T @ _dh_batch(q_rad[:, k], UR5E_DH.d_m[k], UR5E_DH.a_m[k], UR5E_DH.alpha_rad[k])
    out[6] = T @ T_flange_tcp
    return out


class CollisionChecker:
    """Scans trajectories for unwanted contacts in a scene model (see compiler.sim.scene)."""

    def __init__(self, model: mujoco.MjModel, T_flange_tcp: NDArray[np.float64]):
        self.model = model
        self.data = mujoco.MjData(model)
        self.T_flange_tcp = np.asarray(T_flange_tcp, dtype=float)
        names = list(BODY_NAMES[1:]) + ["bow"]
        body_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in names]
        self._geoms: list[tuple[int, NDArray[np.float64], float]] = []  # (moving body slot, centre, radius)
        for g in range(model.ngeom):
            b = int(model.geom_bodyid[g])
            if b in body_ids:
                self._geoms.append((body_ids.index(b), model.geom_pos[g].copy(), float(model.geom_rbound[g])))
        self._names = [self._label(g) for g in range(model.ngeom)]

    def _label(self, g: int) -> str:
        name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g)
        if name:
            return name
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, int(self.model.geom_bodyid[g])) or f"geom {g}"

    def motion_bound_m(self, q_rad: NDArray[np.float64]) -> NDArray[np.float64]:
        """Upper bound [m] of how far any moving geom point travels from sample k-1 to k, shape (n,) (0 at k=0)."""
        W = body_transforms(q_rad, self.T_flange_tcp)
        dR = np.linalg.norm(np.diff(W[:, :, :3, :3], axis=1), axis=(2, 3))  # (7, n-1) Frobenius
        bound = np.zeros(len(q_rad))
        for slot, centre, radius in self._geoms:
            c = W[slot, :, :3, :3] @ centre + W[slot, :, :3, 3]
            step = np.linalg.norm(np.diff(c, axis=0), axis=1) + radius * dR[slot]
            np.maximum(bound[1:], step, out=bound[1:])
        return bound

    def _check(self, q: NDArray[np.float64]) -> tuple[float, list[tuple[int, int, float]]]:
        """Nearest gap [m] (capped at the margin) and the penetrating pairs at joints q (6,)."""
        d = self.data
        d.qpos[:] = q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)
        if d.ncon == 0:
            return COLLISION_MARGIN_M, []
        dist = d.contact.dist[: d.ncon]
        gap = float(min(dist.min(), COLLISION_MARGIN_M))
        if gap >= 0:
            return gap, []
        geom = d.contact.geom[: d.ncon]
        return gap, [(int(a), int(b), float(x)) for (a, b), x in zip(geom, dist) if x < 0]

    def scan(self, q_rad: NDArray[np.float64], every_sample: bool = False) -> CollisionScan:
        """Unwanted contacts along joints (n, 6) [rad]; every_sample checks all samples (for tests)."""
        cum = np.cumsum(self.motion_bound_m(q_rad))
        n = len(q_rad)
        contacts: list[Contact] = []
        k, checks = 0, 0
        while k < n:
            gap, pen = self._check(q_rad[k])
            checks += 1
            seen: set[tuple[str, str]] = set()
            for a, b, x in pen:
                pair = tuple(sorted((self._names[a], self._names[b])))
                if pair not in seen:
                    seen.add(pair)
                    contacts.append(Contact(k, pair[0], pair[1], -x))
            if every_sample or gap < _MIN_STEP_GAP_M:
                k += 1
            else:
                k = max(k + 1, int(np.searchsorted(cum, cum[k] + gap / 2.0, side="left")))
        return CollisionScan(tuple(contacts), checks)
