"""A URDF of the UR5e built from UR's published DH table and inertial parameters.

Link frames are the DH frames as ROS's ur_description lays them out: joint i
sits at Tx(a_{i-1})·Rx(α_{i-1})·Tz(d_i) from link i-1, so link 6 is the tool
flange and the root link is the controller's base frame (not ROS's
`base_link`, which is rotated 180° about z). Masses, centres of mass and
inertia tensors are UR's, as transcribed in Universal_Robots_ROS2_Description
`config/ur5e/physical_parameters.yaml`: each CoM is in the link frame, each
tensor (about the CoM) in the link frame turned by Rx(α_i), i.e. in the DH
frame's orientation. The payload is a point mass fixed to the flange.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from compiler.kinematics.pose import pose_to_matrix
from compiler.kinematics.ur_ik import UR5E_DH, DHTable

JOINT_NAMES = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
LINK_NAMES = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
LINK_MASS_KG = (3.761, 8.058, 2.846, 1.37, 1.3, 0.365)
# CoM [m] in each link frame (ur_description physical_parameters.yaml, ur5e).
LINK_COM_M = (
    (0.0, -0.00193, -0.02561),
    (-0.2125, 0.0, 0.11336),
    (-0.2422, 0.0, 0.0265),
    (0.0, -0.01634, -0.0018),
    (0.0, 0.01634, -0.0018),
    (0.0, 0.0, -0.001159),
)
# Inertia about the CoM [kg m^2]: ixx, ixy, ixz, iyy, iyz, izz (same source).
LINK_INERTIA_KG_M2 = (
    (0.00700210, 0.00000073, -0.00001053, 0.00648091, 0.00049994, 0.00657286),
    (0.01505885, -0.00005400, 0.00000563, 0.33388086, -0.00000181, 0.33247207),
    (0.00399632, -0.00001365, 0.00137272, 0.07879254, -0.00000660, 0.07848510),
    (0.00165491, -0.00000282, -0.00000438, 0.00135962, 0.00010157, 0.00126279),
    (0.00135617, -0.00000274, 0.00000444, 0.00127827, -0.00005048, 0.00096614),
    (0.00018694, 0.00000006, -0.00000017, 0.00018908, -0.00000092, 0.00025756),
)
# UR5e user manual v5.8 (via ur_description joint_limits.yaml).
UR5E_Q_MIN_RAD = (-2 * np.pi, -2 * np.pi, -np.pi, -2 * np.pi, -2 * np.pi, -2 * np.pi)
UR5E_Q_MAX_RAD = (2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi)
UR5E_QD_MAX_RAD_S = (np.pi,) * 6
UR5E_TAU_MAX_N_M = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)

TCP_FRAME = "tcp"
FLANGE_FRAME = "flange"


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Rotation matrix -> URDF roll, pitch, yaw (R = Rz(yaw)·Ry(pitch)·Rx(roll))."""
    pitch = float(np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0])))
    if np.hypot(R[0, 0], R[1, 0]) < 1e-12:  # gimbal lock: put everything in roll
        return float(np.arctan2(-R[1, 2], R[1, 1])), pitch, 0.0
    return float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0]))


def _f(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def ur5e_urdf(tcp_pose: ArrayLike, payload_kg: float, payload_cog_m: ArrayLike, dh: DHTable = UR5E_DH) -> str:
    """URDF text: base, six links, `flange`, `tcp` (flange->TCP pose [m, rad]) and the payload link."""
    links = ['  <link name="base"/>']
    joints = []
    parent = "base"
    for i, name in enumerate(LINK_NAMES):
        a_prev = dh.a_m[i - 1] if i else 0.0
        al_prev = dh.alpha_rad[i - 1] if i else 0.0
        d = dh.d_m[i]
        xyz = (a_prev, -d * np.sin(al_prev), d * np.cos(al_prev))
        ixx, ixy, ixz, iyy, iyz, izz = LINK_INERTIA_KG_M2[i]
        links.append(
            f'  <link name="{name}"><inertial><mass value="{LINK_MASS_KG[i]!r}"/>'
            f'<origin xyz="{_f(LINK_COM_M[i])}" rpy="{dh.alpha_rad[i]!r} 0 0"/>'
            f'<inertia ixx="{ixx!r}" ixy="{ixy!r}" ixz="{ixz!r}" iyy="{iyy!r}" iyz="{iyz!r}" izz="{izz!r}"/>'
            "</inertial></link>"
        )
        joints.append(
            f'  <joint name="{JOINT_NAMES[i]}" type="revolute"><parent link="{parent}"/><child link="{name}"/>'
            f'<origin xyz="{_f(xyz)}" rpy="{al_prev!r} 0 0"/><axis xyz="0 0 1"/>'
            f'<limit lower="{UR5E_Q_MIN_RAD[i]!r}" upper="{UR5E_Q_MAX_RAD[i]!r}" '
            f'effort="{UR5E_TAU_MAX_N_M[i]!r}" velocity="{UR5E_QD_MAX_RAD_S[i]!r}"/></joint>'
        )
        parent = name
    # Flange = DH frame 6 = link 6 turned by Tx(a6)·Rx(α6).
    links.append(f'  <link name="{FLANGE_FRAME}"/>')
    joints.append(
        f'  <joint name="wrist_3-flange" type="fixed"><parent link="wrist_3"/><child link="{FLANGE_FRAME}"/>'
        f'<origin xyz="{dh.a_m[5]!r} 0 0" rpy="{dh.alpha_rad[5]!r} 0 0"/></joint>'
    )
    T_flange_tcp = pose_to_matrix(tcp_pose)
    links.append(f'  <link name="{TCP_FRAME}"/>')
    joints.append(
        f'  <joint name="flange-tcp" type="fixed"><parent link="{FLANGE_FRAME}"/><child link="{TCP_FRAME}"/>'
        f'<origin xyz="{_f(T_flange_tcp[:3, 3])}" rpy="{_f(_rpy(T_flange_tcp[:3, :3]))}"/></joint>'
    )
    links.append(
        f'  <link name="payload"><inertial><mass value="{float(payload_kg)!r}"/>'
        f'<origin xyz="{_f(np.asarray(payload_cog_m, dtype=float))}" rpy="0 0 0"/>'
        '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>'
    )
    joints.append(
        f'  <joint name="flange-payload" type="fixed"><parent link="{FLANGE_FRAME}"/><child link="payload"/>'
        '<origin xyz="0 0 0" rpy="0 0 0"/></joint>'
    )
    return '<?xml version="1.0"?>\n<robot name="ur5e_cellocc">\n' + "\n".join(links + joints) + "\n</robot>\n"
