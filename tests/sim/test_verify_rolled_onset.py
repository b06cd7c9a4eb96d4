"""The physical onset of a rolled note: the first sample where its own string sounds, even while the
string the roll left still rings (is still pressed) within the double-stop tolerance after the onset.
A note whose string starts to sound only later is still measured late, and a third string pressed
in the double stop is still no sound."""
from __future__ import annotations

import numpy as np

from compiler.sim.verify import _Heard, _Sound

WINDOW_N = np.array([[0.3, 6.0]] * 4)
MIN_SPEED = 0.01
A, D, G = 0, 1, 2


def _heard(force_n: np.ndarray, speed_m_s: float = 0.05) -> _Heard:
    """Samples (n, 4) of forces [N], the bow sliding at speed_m_s on every string."""
    n = len(force_n)
    pressed = force_n > 0.0
    in_window = (force_n >= WINDOW_N[:, 0]) & (force_n <= WINDOW_N[:, 1])
    speed = np.full((n, 4), speed_m_s)
    others = pressed.sum(axis=1, keepdims=True) - pressed
    sounding = in_window & (np.abs(speed) >= MIN_SPEED) & (others == 0)
    return _Heard(force_n, speed, np.full((n, 4), 0.06), np.where(pressed, 0.0, 0.001), pressed, in_window, sounding)


def _roll(d_leaves_at: int, a_in_window_at: int, n: int = 20) -> np.ndarray:
    """D -> A: A in its window from sample a_in_window_at, D pressed (lightly) until d_leaves_at."""
    f = np.zeros((n, 4))
    f[:a_in_window_at, A] = 0.1
    f[a_in_window_at:, A] = 0.5
    f[:d_leaves_at, D] = 0.05
    return f


def _onset(f: np.ndarray, rolled_from: int | None, ring_end_k: int = 5, k0: int = 100, chunks: int = 1) -> int:
    snd = _heard(f)
    acc = _Sound((A,), rolled_from, k0 + ring_end_k)
    edges = np.linspace(0, len(f), chunks + 1).astype(int)
    for a, b in zip(edges[:-1], edges[1:]):
        acc.add(k0 + a, snd, a, b, WINDOW_N, MIN_SPEED)
    return acc.first_k - k0


def test_a_rolled_note_starts_where_its_string_sounds_while_the_old_one_still_rings():
    f = _roll(d_leaves_at=3, a_in_window_at=1)
    assert _onset(f, rolled_from=D) == 1
    assert _onset(f, rolled_from=None) == 3  # judged as any note: only once D is left
    assert _onset(f, rolled_from=D, chunks=4) == 1  # the same a chunk at a time


def test_a_rolled_note_whose_string_sounds_late_is_measured_late():
    f = _roll(d_leaves_at=2, a_in_window_at=8)  # A under its window until 8, D long left
    assert _onset(f, rolled_from=D) == 8


def test_the_old_string_may_ring_only_within_the_tolerance():
    f = _roll(d_leaves_at=9, a_in_window_at=1)  # D still pressed 9 samples: past the 5 allowed
    assert _onset(f, rolled_from=D) == 1  # A sounds at once beside the ringing D
    assert _onset(f, rolled_from=D, ring_end_k=0) == 9  # no tolerance: only once D is left


def test_a_third_string_in_the_double_stop_is_no_sound():
    f = _roll(d_leaves_at=3, a_in_window_at=1)
    f[:4, G] = 0.05  # G touched too until 4
    assert _onset(f, rolled_from=D) == 4


def test_the_ringing_samples_do_not_count_as_sounding_time():
    f = _roll(d_leaves_at=3, a_in_window_at=1, n=10)
    snd = _heard(f)
    acc = _Sound((A,), D, 105)
    acc.add(100, snd, 0, 10, WINDOW_N, MIN_SPEED)
    assert acc.first_k == 101 and acc.sounding == 7  # samples 3..9: alone on A
