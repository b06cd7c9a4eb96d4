"""`cellocc listen`: replay a script exactly as verify does and hear the strings it bows.

The script runs through the URScript interpreter a chunk of 2 ms ticks at a time
(`compiler.sim.replay.Replay`); each tick's TCP pose goes through the bow state and the contact
model (`compiler.sounding.sounding_samples`, the one definition of which string is pressed, how
hard, how fast and where). Those 500 Hz controls, interpolated to 44.1 kHz, drive the four
waveguide strings (`compiler.listen.synth`); their bridge forces are summed and radiated
(`RADIATION`), scaled by the gain fitted to the peer's loudness model (`compiler.listen.loudness`).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from compiler.backend.header import ScriptHeader, parse_header
from compiler.bow_state import BowModel
from compiler.contact_force import ContactModel
from compiler.contract import BOW_CHANGE, EVENTS, EventKind
from compiler.errors import ScriptError
from compiler.kinematics.ur5e import UR5eModel
from compiler.schelleng import SchellengNote, StringConstants, schelleng_note
from compiler.listen.synth import SAMPLE_RATE_HZ, Bank, Cascade, butterworth
from compiler.rig import Rig, rig_from_dict
from compiler.sim.cello_geometry import STRING_NAMES
from compiler.sim.replay import Replay
from compiler.sounding import sounding_samples

NOTE_CODES = frozenset(e.code for e in EVENTS if e.kind is EventKind.NOTE and not e.end) | {BOW_CHANGE.code}
# Where a string is bowed before anything has pressed it: 6 cm from the bridge on a 0.69 m string.
DEFAULT_BETA = 0.087
TAIL_S = 0.5  # rendered after the program's last tick: the strings ring out
BLOCK_SAMPLES = 4410  # 0.1 s of sound per synthesis call
# The radiated sound: sound pressure follows the body's acceleration, so a first-order high-pass
# (rising 6 dB per octave below 500 Hz) turns the bridge force into sound; it also levels the
# strings (a string's bridge force goes as Z0 ~ 1/f0). A 30 Hz high-pass drops the bow's DC
# push, a 5 kHz low-pass stands for the body's roll-off.
RADIATION_HP_HZ = 500.0
DC_HP_HZ = 30.0
BODY_LP_HZ = 5000.0


@dataclass(frozen=True, slots=True)
class Controls:
    """Per 2 ms tick k (program time (k + 1)·period_s) and string A..C: force [N], signed bow speed
    [m/s], sounding point [m from the bridge], pressed, sounding; the note and event registers."""

    period_s: float
    force_n: NDArray[np.float64]
    bow_speed_m_s: NDArray[np.float64]
    sounding_point_m: NDArray[np.float64]
    pressed: NDArray[np.bool_]
    sounding: NDArray[np.bool_]
    note_index: NDArray[np.int64]
    event: NDArray[np.int64]

    @property
    def n(self) -> int:
        return len(self.note_index)

    @property
    def time_s(self) -> NDArray[np.float64]:
        return (np.arange(self.n) + 1.0) * self.period_s


@dataclass(frozen=True, slots=True)
class Instrument:
    """One rig's arm, bow, contact model and strings."""

    rig: Rig
    model: UR5eModel
    bow: BowModel
    contact: ContactModel
    strings: StringConstants

    @classmethod
    def from_rig_dict(cls, rig_dict: Mapping[str, Any], rig_path: str = "<rig>") -> Instrument:
        contact = ContactModel.from_rig_dict(rig_dict)
        return cls(rig_from_dict(rig_dict, path=rig_path), UR5eModel.from_rig_dict(rig_dict),
                   BowModel.from_rig_dict(rig_dict), contact, StringConstants.from_contact(contact))

    def header(self, text: str, path: str) -> ScriptHeader:
        """The script's header, ScriptError unless it is a cellocc script for this rig (as verify)."""
        header = parse_header(text, path)
        if header.fields.get("target") not in (None, self.rig.name):
            raise ScriptError(f"the script was compiled for target {header.fields['target']!r}, "
                              f"not {self.rig.name!r}; pass --target", path=path)
        return header

    def controls(self, text: str, path: str, header: ScriptHeader) -> tuple[Controls, str | None]:
        """Replay the script (verify's replay, chunk by chunk) -> the bow's controls per tick, and the
        runtime error that stopped the program (one line), if any."""
        lim, tool = self.rig.limits, self.rig.tool
        run = Replay(text, path, header, self.model, self.rig.safe_joints_rad, lim.control_period_s,
                     tool.payload_kg, tool.payload_cog_m)
        parts: list[tuple] = []
        T_before = None
        for chunk in run.chunks():
            T = self.model.fk_batch(chunk.q_rad)
            s = sounding_samples(self.bow, self.contact, T, chunk.period_s, T_before)
            T_before = T[-1:]
            parts.append((s.force_n, s.bow_speed_m_s, s.sounding_point_m, s.pressed, s.sounding,
                          chunk.note_index, chunk.event))
        cat = [np.concatenate([p[j] for p in parts]) for j in range(7)]
        err = None if run.error is None else run.error.one_line()
        return Controls(run.period_s, *cat), err


def _beta(controls: Controls, strings: StringConstants) -> NDArray[np.float64]:
    """Bow place / string length per tick, held from the last pressed tick while the hair is off."""
    beta = controls.sounding_point_m / strings.length_m
    ok = controls.pressed & np.isfinite(beta)
    out = np.empty_like(beta)
    for k in range(4):
        idx = np.where(ok[:, k], np.arange(controls.n), -1)
        np.maximum.accumulate(idx, out=idx)
        first = beta[ok[:, k], k][0] if ok[:, k].any() else DEFAULT_BETA
        out[:, k] = np.where(idx >= 0, beta[np.maximum(idx, 0), k], first)
    return out


def _radiation(fs: int) -> Cascade:
    return Cascade(np.stack([butterworth("highpass", 1, RADIATION_HP_HZ, fs), butterworth("highpass", 2, DC_HP_HZ, fs),
                             butterworth("lowpass", 2, BODY_LP_HZ, fs)]))


def n_samples(controls: Controls, fs: int = SAMPLE_RATE_HZ, tail_s: float = TAIL_S) -> int:
    """How many samples `render` writes: program time 0 to the last tick plus tail_s."""
    return int(round(((controls.n + 1) * controls.period_s + tail_s) * fs))


def render(controls: Controls, strings: StringConstants, gain: NDArray[np.float64], fs: int = SAMPLE_RATE_HZ,
           tail_s: float = TAIL_S, tracks_out: NDArray[np.float32] | None = None) -> NDArray[np.float64]:
    """The radiated sound [full scale 1] (float32) from program time 0 to the last tick plus `tail_s`: the
    controls interpolated to fs, the string bank, the gain per string (4,), the radiation filter.
    tracks_out (4, n_samples), if given, receives each string's own radiated sound (their sum is the
    sound): where a double stop sounds two pitches at once, each is heard on its string."""
    dt = controls.period_s
    n_audio = n_samples(controls, fs, tail_s)
    bank = Bank(strings, controls.bow_speed_m_s, controls.force_n, _beta(controls, strings), 1.0 / (fs * dt), fs)
    radiate = _radiation(fs)
    each = [_radiation(fs) for _ in range(4)] if tracks_out is not None else None
    out = np.empty(n_audio, np.float32)  # 16-bit output: float32 keeps 24 bits, half the memory of float64
    g = np.asarray(gain, float)
    for j0 in range(0, n_audio, BLOCK_SAMPLES):
        n = min(BLOCK_SAMPLES, n_audio - j0)
        forces = bank.run(j0, n)
        out[j0:j0 + n] = radiate(g @ forces)
        if each is not None:
            for k in range(4):
                tracks_out[k, j0:j0 + n] = each[k](g[k] * forces[k])
    return out


def to_pcm16(audio: NDArray[np.float64]) -> tuple[bytes, int]:
    """Full scale 1 -> 16-bit little-endian PCM, and how many samples were clipped."""
    scaled = np.round(audio * 32767.0)
    clipped = int(np.count_nonzero(np.abs(scaled) > 32767))
    return np.clip(scaled, -32767, 32767).astype("<i2").tobytes(), clipped


def note_spans(controls: Controls, header: ScriptHeader) -> dict[int, tuple[int, int]]:
    """Per note in the header: the first and one past the last tick the program says it plays
    (its note-start or a bow-change event with its index in the note register)."""
    ticks = np.flatnonzero(np.isin(controls.event, list(NOTE_CODES)))
    notes = controls.note_index[ticks]
    values, first = np.unique(notes, return_index=True)
    _, last = np.unique(notes[::-1], return_index=True)
    by_note = {int(v): (int(ticks[f]), int(ticks[len(ticks) - 1 - l]) + 1) for v, f, l in zip(values, first, last)}
    spans = {row.index: by_note[row.index] for row in header.notes if row.index in by_note}
    return spans


def sounding_spans_s(controls: Controls) -> list[tuple[float, float, str]]:
    """Runs of ticks where exactly one string sounds: (start, end [program s], string)."""
    one = controls.sounding.sum(axis=1) == 1
    which = np.where(one, np.argmax(controls.sounding, axis=1), -1)
    change = np.flatnonzero(np.r_[True, which[1:] != which[:-1]])
    ends = np.r_[change[1:], controls.n]
    dt = controls.period_s
    return [(float(a * dt), float(b * dt), STRING_NAMES[int(which[a])]) for a, b in zip(change, ends) if which[a] >= 0]


def pitch_hz(audio: NDArray[np.float64], fs: int, lo_hz: float = 40.0, hi_hz: float = 1000.0) -> float:
    """Autocorrelation pitch: the first lag whose normalised autocorrelation is within 10 % of the
    largest in [1/hi, 1/lo], refined by a parabola; NaN for silence."""
    x = audio - audio.mean()
    if len(x) < int(fs / lo_hz) * 2 or not np.any(x):
        return float("nan")
    nfft = 1 << int(np.ceil(np.log2(2 * len(x))))
    r = np.fft.irfft(np.abs(np.fft.rfft(x, nfft)) ** 2)[: len(x)]
    r = r / np.maximum(r[0], 1e-300) / (1.0 - np.arange(len(x)) / len(x))  # unbiased
    a, b = int(fs / hi_hz), int(fs / lo_hz)
    seg = r[a:b]
    peaks = np.flatnonzero((seg[1:-1] > seg[:-2]) & (seg[1:-1] >= seg[2:])) + 1
    if not len(peaks):
        return float("nan")
    best = seg[peaks].max()
    i = int(peaks[np.argmax(seg[peaks] >= 0.9 * best)])
    y0, y1, y2 = seg[i - 1], seg[i], seg[i + 1]
    den = y0 - 2 * y1 + y2
    lag = a + i + (0.5 * (y0 - y2) / den if den != 0 else 0.0)
    return float(fs / lag)


def rms_dbfs(audio: NDArray[np.float64]) -> float:
    """20·log10 of the RMS against full scale 1 (a full-scale square wave is 0 dBFS, a sine -3)."""
    return float(20.0 * np.log10(max(float(np.sqrt(np.mean(audio ** 2))), 1e-12)))


def _error(pitch: float, expected: float) -> float | None:
    return round(pitch / expected - 1.0, 5) if np.isfinite(pitch) else None


@dataclass(frozen=True, slots=True)
class SecondString:
    """A double stop's second string as heard: its open pitch, the pitch of its own sound over the
    note's middle half, and both strings' levels there in the radiated sound [dBFS]."""

    string: str
    expected_hz: float
    pitch_hz: float
    first_rms_dbfs: float  # the note's `string`
    rms_dbfs: float  # this one
    schelleng: SchellengNote  # this string's bowing against its window

    def to_json(self) -> dict:
        return {"string": self.string, "expected_hz": self.expected_hz,
                "pitch_hz": None if not np.isfinite(self.pitch_hz) else round(self.pitch_hz, 2),
                "pitch_error": _error(self.pitch_hz, self.expected_hz),
                "string_rms_dbfs": {"first": round(self.first_rms_dbfs, 2), "second": round(self.rms_dbfs, 2)},
                "schelleng": self.schelleng.to_json()}


@dataclass(frozen=True, slots=True)
class NoteSound:
    """One note heard: the string it should sound (open), the measured pitch over the middle half of
    its span, its level, and its bowing against Schelleng's window. A double stop's pitch is its first
    string's own (the sum of two open strings a fifth apart has the period of neither), the second
    string's in `double_stop`."""

    note: int
    string: str
    onset_s: float  # program clock, from the replay
    end_s: float
    expected_hz: float
    pitch_hz: float
    rms_dbfs: float
    schelleng: SchellengNote
    double_stop: SecondString | None = None

    @property
    def pitch_errors(self) -> tuple[float, ...]:
        """|pitch / expected - 1| of every string the note sounds (NaN where none was found)."""
        pairs = [(self.pitch_hz, self.expected_hz)]
        if self.double_stop is not None:
            pairs.append((self.double_stop.pitch_hz, self.double_stop.expected_hz))
        return tuple(abs(p / e - 1.0) for p, e in pairs)

    def to_json(self) -> dict:
        out = {"note": self.note, "string": self.string, "onset_s": round(self.onset_s, 4),
               "end_s": round(self.end_s, 4), "expected_hz": self.expected_hz,
               "pitch_hz": None if not np.isfinite(self.pitch_hz) else round(self.pitch_hz, 2),
               "pitch_error": _error(self.pitch_hz, self.expected_hz), "rms_dbfs": round(self.rms_dbfs, 2),
               "schelleng": self.schelleng.to_json()}
        if self.double_stop is not None:
            out["double_stop"] = self.double_stop.to_json()
        return out


def hear_notes(controls: Controls, header: ScriptHeader, audio: NDArray[np.float64], strings: StringConstants,
               fs: int = SAMPLE_RATE_HZ, tracks: NDArray[np.float32] | None = None) -> list[NoteSound]:
    """Per note of the header that the program plays: pitch and level over the middle half of its
    span, and the Schelleng check over its ticks on its string. A double stop needs `tracks` (render's
    tracks_out): each of its strings' pitch is measured on that string's own sound."""
    out = []
    dt = controls.period_s
    spans = note_spans(controls, header)
    for row in header.notes:
        if row.index not in spans:
            continue
        k0, k1 = spans[row.index]
        s = STRING_NAMES.index(row.string)
        t0, t1 = k0 * dt, k1 * dt
        a, b = int((t0 + 0.25 * (t1 - t0)) * fs), int((t0 + 0.75 * (t1 - t0)) * fs)
        mid = audio[a:b]
        def check_on(s: int) -> SchellengNote:
            return schelleng_note(strings, row.index, s, controls.force_n[k0:k1, s], controls.bow_speed_m_s[k0:k1, s],
                                  controls.sounding_point_m[k0:k1, s], controls.sounding[k0:k1, s])

        check = check_on(s)
        second = None
        pitch = pitch_hz(mid, fs)
        if row.double_stop is not None:
            if tracks is None:
                raise ValueError(f"note {row.index} is a double stop: hear_notes needs the strings' tracks")
            s2 = STRING_NAMES.index(row.double_stop)
            pitch = pitch_hz(tracks[s, a:b], fs)
            second = SecondString(row.double_stop, float(strings.f0_hz[s2]), pitch_hz(tracks[s2, a:b], fs),
                                  rms_dbfs(tracks[s, a:b]), rms_dbfs(tracks[s2, a:b]), check_on(s2))
        out.append(NoteSound(row.index, row.string, t0, t1, float(strings.f0_hz[s]), pitch, rms_dbfs(mid), check,
                             second))
    return out


OPEN_PITCHES = (36, 43, 50, 57)  # C2 G2 D3 A3 (MIDI)
FINGERED_NOTE = "fingered notes sound as their open string: the arm has no left hand"


@dataclass(frozen=True, slots=True)
class ListenResult:
    """The rendered sound (full scale 1, SAMPLE_RATE_HZ) with its report (JSON-ready) and warnings
    (one line each: Schelleng's window, fingered notes, clipping, a program that stopped)."""

    audio: NDArray[np.float64]
    pcm16: bytes
    report: dict[str, Any]
    warnings: tuple[str, ...]
    controls: Controls
    header: ScriptHeader
    notes: tuple[NoteSound, ...]


def listen(text: str, path: str, instrument: Instrument, gain_db=None) -> ListenResult:
    """Replay `text` (a cellocc script for the instrument's rig) and render it; ScriptError for bad input."""
    import time

    from compiler.listen.loudness import LOUDNESS_GAIN_DB

    t_start = time.perf_counter()
    header = instrument.header(text, path)
    controls, runtime_error = instrument.controls(text, path, header)
    t_replay = time.perf_counter() - t_start
    gain_db = LOUDNESS_GAIN_DB if gain_db is None else gain_db
    gain = 10.0 ** (np.asarray(gain_db, float) / 20.0)
    doubles = any(r.double_stop is not None for r in header.notes)
    tracks = np.empty((4, n_samples(controls)), np.float32) if doubles else None
    audio = render(controls, instrument.strings, gain, tracks_out=tracks)
    t_synth = time.perf_counter() - t_start - t_replay
    pcm, clipped = to_pcm16(audio)
    notes = tuple(hear_notes(controls, header, audio, instrument.strings, tracks=tracks))
    warnings: list[str] = []
    start = header.program_start_s
    for ns in notes:
        checks = [(ns.string, ns.schelleng)] + ([] if ns.double_stop is None else
                                                [(ns.double_stop.string, ns.double_stop.schelleng)])
        for string, c in checks:
            if not c.verdict:
                continue
            row = header.notes[ns.note] if ns.note < len(header.notes) else None
            place = f"bar {row.bar} beat {row.beat:g} (note {ns.note}, {ns.onset_s - start:.3f} s)" if row else f"note {ns.note}"
            warnings.append(f"{place}: {c.verdict}: {c.force_n:.2f} N on {string} at {c.bow_speed_m_s:.3f} m/s, "
                            f"{c.sounding_point_m * 1000:.0f} mm from the bridge; Schelleng's window "
                            f"{c.force_min_n:.2f}-{c.force_max_n:.2f} N")
    fingered = sum(1 for r in header.notes if r.pitch not in OPEN_PITCHES)
    if fingered:
        warnings.append(f"{fingered} fingered note(s): {FINGERED_NOTE}")
    if clipped:
        warnings.append(f"{clipped} sample(s) clipped at full scale")
    if runtime_error:
        warnings.append(f"the program stops: {runtime_error}; the sound ends there")
    peak = float(np.abs(audio).max()) if len(audio) else 0.0
    first = min((ns.onset_s for ns in notes), default=None)
    approach = audio[: int(first * SAMPLE_RATE_HZ)] if first else audio[:0]
    errors = [e for ns in notes for e in ns.pitch_errors if np.isfinite(e)]
    duration = len(audio) / SAMPLE_RATE_HZ
    elapsed = time.perf_counter() - t_start
    report = {
        "script": header.program_name,
        "target": instrument.rig.name,
        "sample_rate_hz": SAMPLE_RATE_HZ,
        "duration_s": round(duration, 4),
        "notes": len(header.notes),
        "notes_heard": len(notes),
        "fingered_notes": fingered,
        "open_string_hz": {s: float(f) for s, f in zip(STRING_NAMES, instrument.strings.f0_hz)},
        "gain_db": dict(zip(STRING_NAMES, map(float, gain_db))),
        "peak_dbfs": round(20 * np.log10(max(peak, 1e-12)), 2),
        "clipped_samples": clipped,
        "approach_rms_over_peak": round(float(np.sqrt(np.mean(approach ** 2))) / peak, 6) if len(approach) and peak else None,
        "max_pitch_error": round(max(errors), 5) if errors else None,
        "schelleng": {v: sum(c.verdict == v for ns in notes for c in
                             (ns.schelleng, *(() if ns.double_stop is None else (ns.double_stop.schelleng,))))
                      for v in ("surface sound", "raucous")},
        "sounding_spans_s": [[round(a, 3), round(b, 3), s] for a, b, s in sounding_spans_s(controls)],
        "note_sounds": [ns.to_json() for ns in notes],
        "warnings": warnings,
        "runtime_error": runtime_error,
        "realtime_factor": round(duration / max(elapsed, 1e-9), 1),
        "compute_s": {"replay": round(t_replay, 3), "synthesis": round(t_synth, 3), "total": round(elapsed, 3)},
    }
    return ListenResult(audio, pcm, report, tuple(warnings), controls, header, notes)
