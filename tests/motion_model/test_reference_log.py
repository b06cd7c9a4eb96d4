"""The motion model against the real UR5e: its RTDE logs of movel(pose, t=...) notes.

The log test skips when ../shared (beside the checkout) is absent; the fit
itself is checked always, on a synthetic 8 ms trace built from the model.
"""
import numpy as np
import pytest

import rtde_log
from compiler.motion_model import move_profile

needs_shared = pytest.mark.skipif(
    not (rtde_log.REFERENCE / "twinkle-ur5e-rtde.csv").is_file(),
    reason=f"reference RTDE logs not found in {rtde_log.REFERENCE} (the shared folder beside the checkout)",
)


def synthetic_trace(D: float, T: float, offset_s: float, noise_m: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows every 8 ms of a move of D [m] lasting T [s] that starts offset_s after row 3."""
    rng = np.random.default_rng(seed)
    t = np.arange(-3, int(T / rtde_log.ROW_PERIOD_S) + 4) * rtde_log.ROW_PERIOD_S
    x = np.asarray(move_profile(D, 1.2, 0.25, T).s(t - offset_s))
    return t, x + rng.normal(0.0, noise_m, size=t.shape)


@pytest.mark.parametrize("D, T", [(0.0075, 0.25), (0.03, 0.5), (0.118, 1.0)])
def test_fit_recovers_a_model_move(D, T):
    t, x = synthetic_trace(D, T, offset_s=-0.003, noise_m=2e-5, seed=1)
    duration, rms = rtde_log.fit_note(t, x, D, T_guess=T * 1.1, keep_accel=False)
    assert duration == pytest.approx(T, abs=1e-3)
    assert rms < 3e-5
    _, rms_keep = rtde_log.fit_note(t, x, D, T_guess=T, keep_accel=True)
    assert rms_keep > 2 * rms  # the alternative shape does not fit a time-scaled move


@needs_shared
@pytest.mark.parametrize("piece, min_notes", [("twinkle", 30), ("paganini", 15)])
def test_real_notes_last_t_and_follow_the_time_scaled_profile(piece, min_notes):
    fits = rtde_log.measure(piece)
    s = rtde_log.summary(fits)
    assert s["notes"] >= min_notes
    # Executed durations: median within 2 ms of t, none off by more than 15 ms (the 0.25 s notes).
    assert s["median_abs_duration_error_ms"] < 2.0
    assert s["max_abs_duration_error_ms"] < 15.0
    # Shape: the model fits the TCP's travel to < 0.1 mm rms; keeping a = 1.2 m/s² is 5x worse.
    assert s["median_rms_mm"] < 0.1 and s["max_rms_mm"] < 0.15
    assert s["median_keep_accel_rms_mm"] > 5 * s["median_rms_mm"]
    # Peak speed within a few % of the model's cruise speed.
    assert abs(s["median_peak_speed_ratio"] - 1.0) < 0.05
