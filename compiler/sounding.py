"""Which string sounds, sample by sample: the bow state and the force model applied to TCP poses.

One implementation for everything that judges sound from motion: verify (which notes sound, and
when), the emulator (`actual_TCP_force`) and listen (the bowed-string synthesis). For TCP poses
(n, 4, 4) sampled every `dt_s`, per string A, D, G, C (columns):

- `force_n`: the hair's normal force on the string, with the hair's deflection shared between
  the strings it presses (`ContactModel.contact`); 0 in the air;
- `bow_speed_m_s`: how fast the hair slides along itself over the string, signed
  (d hair_place_m / dt; > 0: the contact moves toward the tip, i.e. a down-bow);
- `hair_place_m`, `sounding_point_m`: where on the hair and on the string (m from the bridge);
- `deflected_gap_m`: the gap left once hair and strings have deflected (0 where pressed);
- `sounding`: the string is pressed with a force inside its window, the hair slides at least
  `min_bow_speed_m_s`, and it presses no other string (notes on one string need `sounding`);
  `sounding_together` judges a double stop: each of its strings so, pressing no string but them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from compiler.bow_state import BowModel, BowState, as_transforms
from compiler.contact_force import ContactModel


@dataclass(frozen=True, slots=True)
class SoundingSamples:
    """Per sample and string (n, 4), columns A..C; see the module docstring."""

    force_n: NDArray[np.float64]
    bow_speed_m_s: NDArray[np.float64]
    hair_place_m: NDArray[np.float64]
    sounding_point_m: NDArray[np.float64]
    deflected_gap_m: NDArray[np.float64]
    pressed: NDArray[np.bool_]
    in_window: NDArray[np.bool_]
    sounding: NDArray[np.bool_]
    state: BowState


def sounding_samples(bow: BowModel, contact: ContactModel, T_base_tcp: ArrayLike, dt_s: float,
                     T_before: ArrayLike | None = None) -> SoundingSamples:
    """The sound of n TCP poses (n, 4, 4) or (n, 6) sampled every dt_s [s].

    Bow speed is the backward difference of the hair place; T_before, the pose one sample
    before the first (the previous chunk's last), gives the first sample's; without it the first
    sample takes the second's (a single sample: 0).
    """
    T = as_transforms(T_base_tcp)
    if T_before is not None:
        T = np.concatenate([as_transforms(T_before)[-1:], T])
    st = bow.state(T)
    u = st.hair_place_m
    speed = np.diff(u, axis=0) / dt_s
    if T_before is not None:
        st = _drop_first(st)
        u = st.hair_place_m
    elif len(u) > 1:
        speed = np.concatenate([speed[:1], speed])
    else:
        speed = np.zeros_like(u)
    c = contact.contact(st, bow.hair_length_m)
    pressed = c.force_n > 0.0
    in_window = contact.in_window(c.force_n)
    others = pressed.sum(axis=1, keepdims=True) - pressed  # strings pressed besides each one
    sounding = in_window & (np.abs(speed) >= contact.min_bow_speed_m_s) & (others == 0)
    return SoundingSamples(c.force_n, speed, u, st.sounding_point_m, c.deflected_gap_m, pressed, in_window,
                           sounding, st)


def sounding_together(pressed: NDArray[np.bool_], in_window: NDArray[np.bool_], bow_speed_m_s: NDArray[np.float64],
                      strings: list[int], min_bow_speed_m_s: float) -> NDArray[np.bool_]:
    """(n, len(strings)): each of `strings` (column indices 0 A .. 3 C, a double stop's two) sounds as
    part of the set: pressed with a force in its window, the hair sliding at least min_bow_speed_m_s,
    and no string outside the set pressed. For one string, `SoundingSamples.sounding`'s column."""
    outside = np.ones(pressed.shape[1], dtype=bool)
    outside[strings] = False
    alone = ~pressed[:, outside].any(axis=1, keepdims=True)
    return pressed[:, strings] & in_window[:, strings] & (np.abs(bow_speed_m_s[:, strings]) >= min_bow_speed_m_s) & alone


def _drop_first(st: BowState) -> BowState:
    return BowState(*(getattr(st, f)[1:] for f in BowState.__slots__))
