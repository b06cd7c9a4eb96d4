"""Measure the reference UR5e's executed movel notes in its RTDE logs (../shared/reference).

Each note was `movel(pose, t=duration)` with the defaults a = 1.2 m/s²,
v = 0.25 m/s, starting and ending at rest. For every note this finds the
rows of its move (from its START label to the next note's or crossing's
START), projects the TCP position on the stroke line and fits a profile's
start time and duration by least squares. Fitting the profile of
`compiler.motion_model` and the alternative that keeps a = 1.2 m/s² and
lowers the cruise speed tells which one the controller runs.
Run as a script to print the figures quoted in docs/interpreter.md.
"""
from __future__ import annotations

import csv
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import mido
import numpy as np
from scipy.optimize import least_squares

from compiler.motion_model import move_profile

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
REFERENCE = SHARED / "reference"
PIECES = {"twinkle": ("twinkle-ur5e-rtde.csv", "twinkle-open.mid"), "paganini": ("paganini-ur5e-rtde.csv", "paganini.mid")}
MOVEL_A_M_S2, MOVEL_V_M_S = 1.2, 0.25
ROW_PERIOD_S = 0.008
# A gap between rows longer than this is an RTDE dropout [s].
DROPOUT_S = 0.05
# A note whose TCP leaves its start-end segment by more than this [m] was not one movel.
OFF_SEGMENT_M = 0.001
# Strokes shorter than this [m] are too short to fit a shape to.
MIN_STROKE_M = 0.004


@dataclass(frozen=True)
class NoteFit:
    index: int
    requested_s: float
    stroke_m: float
    duration_s: float  # fitted duration of the time-scaled profile
    rms_m: float  # its residual
    keep_accel_duration_s: float  # fitted duration when a stays 1.2 m/s²
    keep_accel_rms_m: float
    peak_m_s: float  # largest TCP speed, row-to-row differences averaged over 3 rows
    model_peak_m_s: float  # the model's cruise (peak) speed for (stroke, t)
    model_t_accel_s: float  # the model's ramp length
    label_interval_s: float  # START label to END label (8 ms rows)


def midi_durations_s(path: Path) -> list[float]:
    """Durations [s] of the notes of a one-track MIDI file, in onset order."""
    t, on, notes = 0.0, {}, []
    for msg in mido.MidiFile(path):
        t += msg.time
        if msg.type == "note_on" and msg.velocity > 0:
            on[msg.note] = t
        elif msg.type in ("note_off", "note_on") and msg.note in on:
            start = on.pop(msg.note)
            notes.append((start, t - start))
    return [d for _, d in sorted(notes)]


def read_log(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {
        "t": np.array([float(r["timestamp_robot"]) for r in rows]),
        "label": np.array([r["event_label"] for r in rows]),
        "p": np.array([[float(r[f"TCP_pose_{k}"]) for k in "xyz"] for r in rows]),
    }


def note_windows(log: dict[str, np.ndarray], requested_s: list[float]) -> list[tuple[int, int, int | None, bool]]:
    """(first row, last row, END row or None, clean) of each note's move, in score order.

    A note starts where the label changes to "START <s>_bow" (the first label
    is left over from before the program, so its rows are skipped) and lasts
    until the next START. A stretch much longer than its note (by more than
    half the next note) hides a dropped END->START pair: it is split at its
    longest dropout, and both halves are marked not clean. A note whose rows
    have any dropout is not clean either.
    """
    lab, t = log["label"], log["t"]
    starts = [i for i in range(1, len(lab)) if lab[i] != lab[i - 1] and lab[i].startswith("START")] + [len(lab)]
    out: list[tuple[int, int, int | None, bool]] = []
    for j in range(len(starts) - 1):
        i0, i1 = starts[j], starts[j + 1] - 1
        if not lab[i0].endswith("_bow"):
            continue  # a crossing
        k = len(out)
        span = t[min(i1 + 1, len(t) - 1)] - t[i0]
        if k + 1 < len(requested_s) and span > requested_s[k] + 0.5 * requested_s[k + 1]:
            g = i0 + 1 + int(np.argmax(np.diff(t[i0:i1 + 1])))
            out.append((i0, g - 1, None, False))
            out.append((g, i1, _end_row(lab, g, i1), False))
            continue
        clean = not np.any(np.diff(t[i0:i1 + 1]) > DROPOUT_S)
        out.append((i0, i1, _end_row(lab, i0, i1), bool(clean)))
    return out


def _end_row(lab: np.ndarray, i0: int, i1: int) -> int | None:
    return next((i for i in range(i0, i1 + 1) if lab[i].startswith("END")), None)


def _keep_accel_s(D: float, T: float, t: np.ndarray) -> np.ndarray:
    """Trapezoid with a = 1.2 m/s² whose cruise speed makes it last T (triangle if it cannot)."""
    a = MOVEL_A_M_S2
    disc = a * a * T * T - 4 * a * D
    if disc < 0:
        a = 4 * D / (T * T)
        vc = a * T / 2
    else:
        vc = (a * T - math.sqrt(disc)) / 2
    ta = vc / a
    t = np.clip(t, 0, T)
    return np.where(t <= ta, 0.5 * a * t**2, np.where(t < T - ta, 0.5 * a * ta**2 + vc * (t - ta), D - 0.5 * a * (T - t) ** 2))


def fit_note(t: np.ndarray, x: np.ndarray, D: float, T_guess: float, keep_accel: bool) -> tuple[float, float]:
    """(duration, rms) of the profile fitted to the projected displacement x (n,) [m] at times t (n,) [s]
    relative to the START row; the fitted start time is free."""

    def model(params: np.ndarray) -> np.ndarray:
        t0, T = params
        T = max(T, 1e-3)
        if keep_accel:
            return _keep_accel_s(D, T, t - t0)
        return np.asarray(move_profile(D, MOVEL_A_M_S2, MOVEL_V_M_S, T).s(t - t0))

    res = least_squares(lambda p: model(p) - x, x0=[0.0, T_guess])
    return float(res.x[1]), float(np.sqrt(np.mean(res.fun**2)))


def measure(piece: str) -> list[NoteFit]:
    csv_name, midi_name = PIECES[piece]
    log = read_log(REFERENCE / csv_name)
    requested = midi_durations_s(REFERENCE / midi_name)
    windows = note_windows(log, requested)
    if len(windows) != len(requested):
        raise ValueError(f"{piece}: {len(windows)} note moves in the log, {len(requested)} notes in the MIDI file")
    fits = []
    for k, ((i0, i1, end, clean), T_req) in enumerate(zip(windows, requested)):
        if not clean or end is None:
            continue
        # From three rest rows before START to three after END: the arm may move during a rest.
        lo, i1 = max(i0 - 3, 0), min(end + 2, i1)
        t, p = log["t"][lo:i1 + 1], log["p"][lo:i1 + 1]
        p_from, p_to = p[:3].mean(0), p[-3:].mean(0)
        D = float(np.linalg.norm(p_to - p_from))
        if D < MIN_STROKE_M:
            continue
        e = (p_to - p_from) / D
        x = (p - p_from) @ e
        off_line = np.linalg.norm((p - p_from) - np.outer(x, e), axis=1)
        if x.min() < -OFF_SEGMENT_M or x.max() > D + OFF_SEGMENT_M or off_line.max() > OFF_SEGMENT_M:
            continue  # not one straight stroke (a bow change inside the note)
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)
        t = t - log["t"][i0]
        peak = float(np.convolve(speed, np.ones(3) / 3, mode="valid").max())
        prof = move_profile(D, MOVEL_A_M_S2, MOVEL_V_M_S, T_req)
        d, rms = fit_note(t, x, D, T_req, keep_accel=False)
        dk, rmsk = fit_note(t, x, D, T_req, keep_accel=True)
        interval = float(log["t"][end] - log["t"][i0]) if end is not None else float("nan")
        fits.append(NoteFit(k, T_req, D, d, rms, dk, rmsk, peak, prof.cruise_speed,
                            prof.t_accel_s, interval))
    return fits


def summary(fits: list[NoteFit]) -> dict[str, float]:
    err = np.array([f.duration_s - f.requested_s for f in fits])
    interval_err = np.array([f.label_interval_s - f.requested_s for f in fits if math.isfinite(f.label_interval_s)])
    return {
        "notes": len(fits),
        "median_abs_duration_error_ms": float(np.median(np.abs(err)) * 1e3),
        "max_abs_duration_error_ms": float(np.max(np.abs(err)) * 1e3),
        "median_label_interval_error_ms": float(np.median(interval_err) * 1e3),
        "median_rms_mm": float(np.median([f.rms_m for f in fits]) * 1e3),
        "max_rms_mm": float(np.max([f.rms_m for f in fits]) * 1e3),
        "median_keep_accel_rms_mm": float(np.median([f.keep_accel_rms_m for f in fits]) * 1e3),
        "max_keep_accel_rms_mm": float(np.max([f.keep_accel_rms_m for f in fits]) * 1e3),
        "median_peak_speed_ratio": float(np.median([f.peak_m_s / f.model_peak_m_s for f in fits])),
        "max_peak_speed_deviation": float(np.max([abs(f.peak_m_s / f.model_peak_m_s - 1) for f in fits])),
        "strokes_mm": (float(min(f.stroke_m for f in fits) * 1e3), float(max(f.stroke_m for f in fits) * 1e3)),
    }


if __name__ == "__main__":
    for name in sys.argv[1:] or list(PIECES):
        fits = measure(name)
        print(name, summary(fits))
        for f in fits:
            print(f"  note {f.index:2d} t={f.requested_s:.3f} D={f.stroke_m * 1e3:6.1f} mm fit={f.duration_s:.4f} s "
                  f"rms={f.rms_m * 1e3:.3f} mm | keep-a fit={f.keep_accel_duration_s:.4f} rms={f.keep_accel_rms_m * 1e3:.3f} mm"
                  f" | peak {f.peak_m_s:.4f} vs {f.model_peak_m_s:.4f} m/s, ramp {f.model_t_accel_s:.3f} s"
                  f" | labels {f.label_interval_s:.3f} s")
