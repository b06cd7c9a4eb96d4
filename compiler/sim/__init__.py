"""Simulation: the URScript interpreter, the MuJoCo scene, the rig fit and `cellocc verify`."""
import os

# Offscreen rendering needs a GL backend chosen before MuJoCo is first
# imported; EGL works headless here (FACTS.md §6). An explicit MUJOCO_GL wins.
os.environ.setdefault("MUJOCO_GL", "egl")
