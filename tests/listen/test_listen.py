"""cellocc listen: the real replay of compiled scripts through the bowed-string synthesis.

Twinkle is compiled with the shipped rig and replayed whole (the controls of every tick); only its
first seconds are rendered. The loudness and Schelleng tests drive the strings with synthetic
controls, said so in their names.
"""
from __future__ import annotations

import io
import json
import wave
from dataclasses import replace
from pathlib import Path

import mido
import numpy as np
import pytest
import yaml

from compiler.cli import main
from compiler.driver import CompileOptions, compile_score
from compiler.listen.loudness import LOUDNESS_GAIN_DB, fit_loudness
from compiler.listen.render import Controls, Instrument, hear_notes, note_spans, pitch_hz, render, rms_dbfs
from compiler.schelleng import (MU_DYNAMIC, MU_STATIC, RAUCOUS, SURFACE, WINDOW_R_OVER_Z0, force_limits_n,
                                       schelleng_note)
from compiler.listen.synth import SAMPLE_RATE_HZ

REPO = Path(__file__).resolve().parents[2]
RIG_PATH = REPO / "targets" / "ur5e_cello.yaml"
FS = SAMPLE_RATE_HZ
HEAD_S = 6.6  # Twinkle's approach and its first eight notes (D D A A A A A D)


@pytest.fixture(scope="module")
def instrument() -> Instrument:
    return Instrument.from_rig_dict(yaml.safe_load(RIG_PATH.read_text()), str(RIG_PATH))


@pytest.fixture(scope="module")
def twinkle(instrument):
    text = compile_score(REPO / "scores" / "twinkle.mid").script
    header = instrument.header(text, "twinkle.script")
    controls, error = instrument.controls(text, "twinkle.script", header)
    assert error is None
    return header, controls


def _window(controls: Controls, a: int, b: int) -> Controls:
    """Ticks a .. b - 1 of the controls."""
    return replace(controls, **{f: getattr(controls, f)[a:b] for f in
                                ("force_n", "bow_speed_m_s", "sounding_point_m", "pressed", "sounding", "note_index",
                                 "event")})


def _head(controls: Controls, t_s: float) -> Controls:
    return _window(controls, 0, int(t_s / controls.period_s))


@pytest.fixture(scope="module")
def twinkle_head(twinkle, instrument):
    header, controls = twinkle
    head = _head(controls, HEAD_S)
    audio = render(head, instrument.strings, 10 ** (np.asarray(LOUDNESS_GAIN_DB) / 20))
    return header, head, audio


def test_twinkle_notes_sound_at_their_open_strings_pitch(twinkle_head, instrument):
    header, head, audio = twinkle_head
    spans = note_spans(head, header)
    whole = [i for i, (k0, k1) in spans.items() if k1 < head.n - 1]
    assert len(whole) >= 7
    heard = {ns.note: ns for ns in hear_notes(head, header, audio, instrument.strings)}
    for i in whole:
        ns = heard[i]
        assert ns.string == header.notes[i].string
        assert abs(ns.pitch_hz / ns.expected_hz - 1.0) < 0.02, (i, ns.string, ns.pitch_hz)
    assert any(heard[i].end_s - heard[i].onset_s < 0.2 for i in whole)  # note 1: 0.164 s on D before a crossing


def _all_in_pitch(header, controls, instrument) -> None:
    audio = render(controls, instrument.strings, 10 ** (np.asarray(LOUDNESS_GAIN_DB) / 20))
    heard = hear_notes(controls, header, audio, instrument.strings)
    assert len(heard) == len(header.notes) == 42
    off = {ns.note: round(ns.pitch_hz, 1) for ns in heard if not abs(ns.pitch_hz / ns.expected_hz - 1.0) < 0.02}
    assert not off, off


def test_every_twinkle_note_sounds_at_its_open_strings_pitch(twinkle, instrument):
    """The default motion; notes 15 and 29 (0.17 s before a lifted crossing) missed until the dynamics
    pass chose their force for the speed their stroke reaches and the moves lowering pressed to it at
    the bow change (it had ramped the depth from the note before over the short stroke)."""
    _all_in_pitch(*twinkle, instrument)


def test_every_twinkle_note_sounds_at_its_open_strings_pitch_with_legato(instrument):
    text = compile_score(REPO / "scores" / "twinkle.mid", CompileOptions(motion="legato")).script
    header = instrument.header(text, "twinkle.script")
    controls, error = instrument.controls(text, "twinkle.script", header)
    assert error is None
    _all_in_pitch(header, controls, instrument)


def _short_notes(header, controls) -> list[tuple[int, int, int]]:
    """(string index, first tick, end tick) of the notes shorter than 0.2 s: those before a crossing."""
    spans = note_spans(controls, header)
    return [("ADGC".index(r.string), *spans[r.index]) for r in header.notes if r.index in spans
            and (spans[r.index][1] - spans[r.index][0]) * controls.period_s < 0.2]


def _pitch_error_at(controls: Controls, instrument, string: int, k0: int, k1: int, force_n: float) -> float:
    """The note's pitch error over its middle half with its force replaced by force_n, rendered from
    0.6 s before it (its string already in motion) to 50 ms after it."""
    a = max(k0 - 300, 0)
    F = controls.force_n.copy()
    F[k0:k1, string] = np.where(F[k0:k1, string] > 0, force_n, 0.0)
    part = replace(_window(controls, a, k1 + 25), force_n=F[a:k1 + 25])
    audio = render(part, instrument.strings, np.ones(4), tail_s=0.0)
    t0, t1 = (k0 - a) * part.period_s, (k1 - a) * part.period_s
    mid = audio[int((t0 + 0.25 * (t1 - t0)) * FS):int((t0 + 0.75 * (t1 - t0)) * FS)]
    return abs(pitch_hz(mid, FS) / instrument.strings.f0_hz[string] - 1.0)


def test_short_a_notes_sound_their_pitch_inside_the_window_but_not_near_f_max(twinkle, instrument):
    """Why Twinkle's short notes missed until the dynamics pass chose their force for the speed their
    stroke reaches: the attack after the bow change at that operating point, not the measurement. The two 0.17 s notes on A (15 and 22; the bow reverses into them, a crossing
    follows) are rendered from their replayed controls with the force over the note replaced: at 0.5
    and 0.7 F_max and the window's geometric middle they sound A within 2 %; at 1.5 N (0.9 F_max at
    0.086 m/s, 68 mm from the bridge) neither has a pitch in its middle half, which starts 42 ms
    after the reversal (steady bowing there settles after 0.16-0.22 s: bench_listen.py --settle).
    The short notes on D (1 and 29) are chaotic rather than graded: note 1 misses at 0.577 F_max and
    at 0.8 F_max and sounds at 0.58 and 0.9 (README, Listen)."""
    header, controls = twinkle
    short = [n for n in _short_notes(header, controls) if n[0] == 0]
    assert len(short) == 2  # notes 15 and 22
    for string, k0, k1 in short:
        v = float(np.median(np.abs(controls.bow_speed_m_s[k0:k1, string])))
        sp = float(np.median(controls.sounding_point_m[k0:k1, string]))
        lo, hi = force_limits_n(instrument.strings, string, v, sp)
        assert 0.85 < 1.5 / hi < 1.0  # 1.5 N is inside the window, near F_max
        for force in (0.5 * hi, float(np.sqrt(lo * hi)), 0.7 * hi):
            assert _pitch_error_at(controls, instrument, string, k0, k1, force) < 0.02, (k0, force / hi)
        assert not _pitch_error_at(controls, instrument, string, k0, k1, 1.5) < 0.02, k0  # NaN or off


# -- synthetic controls: one string bowed steadily -----------------------------------------------

def _steady(instrument, string: int, speed_m_s: float, force_n: float, sounding_point_m: float, bowed_s: float = 1.5,
            lifted_s: float = 0.0) -> np.ndarray:
    dt = 0.002
    n = int((bowed_s + lifted_s) / dt)
    t = (np.arange(n) + 1) * dt
    F, V = np.zeros((n, 4)), np.zeros((n, 4))
    on = t <= bowed_s
    F[on, string] = force_n
    V[:, string] = speed_m_s * np.clip(t / 0.05, 0.0, 1.0)  # the arm's attack, 5 m/s^2
    pressed = F > 0
    c = Controls(dt, F, V, np.full((n, 4), sounding_point_m), pressed, pressed, np.zeros(n, np.int64),
                 np.zeros(n, np.int64))
    return render(c, instrument.strings, np.ones(4), tail_s=0.0)


@pytest.mark.parametrize("string", range(4))
def test_synthetic_loudness_rises_with_bow_speed(instrument, string):
    s = instrument.strings
    sp = 0.09  # 9 cm from the bridge: one force lies inside Schelleng's window from 0.09 to 0.25 m/s
    lo, _ = force_limits_n(s, string, 0.25, sp)
    _, hi = force_limits_n(s, string, 0.09, sp)
    assert lo < hi
    force = float(np.sqrt(lo * hi))
    levels = [rms_dbfs(_steady(instrument, string, v, force, sp)[int(0.5 * FS):]) for v in (0.09, 0.15, 0.25)]
    assert levels[0] < levels[1] < levels[2]
    assert levels[2] - levels[0] > 5.0  # the ideal Helmholtz motion: 20 log10(0.25 / 0.09) = 8.9 dB


@pytest.mark.parametrize("string", range(4))
def test_synthetic_loudness_rises_with_force_inside_the_window(instrument, string):
    lo, hi = force_limits_n(instrument.strings, string, 0.12, 0.06)
    soft, hard = (rms_dbfs(_steady(instrument, string, 0.12, f, 0.06)[int(0.5 * FS):]) for f in (1.1 * lo, 0.9 * hi))
    assert hard > soft + 0.5


@pytest.mark.parametrize("string", range(4))
def test_synthetic_string_falls_silent_when_the_bow_is_lifted(instrument, string):
    audio = _steady(instrument, string, 0.12, float(np.sqrt(np.prod(force_limits_n(instrument.strings, string, 0.12,
                                                                                     0.06)))), 0.06, 1.0, 2.5)
    bowed = np.sqrt(np.mean(audio[int(0.5 * FS):FS] ** 2))
    after = np.sqrt(np.mean(audio[int(3.0 * FS):] ** 2))  # 2 s after the lift
    assert bowed > 0.05
    assert after < 0.01 * bowed


def test_loudness_gains_are_the_fit_and_follow_the_peer_within_2_db(instrument):
    fit = fit_loudness(instrument.contact, instrument.bow.hair_length_m, instrument.strings)
    assert np.allclose(fit.gain_db, LOUDNESS_GAIN_DB, atol=0.05), fit.gain_db
    assert fit.max_residual_db <= 2.0, fit.to_json()
    assert len(fit.rows) == 28


def test_schelleng_limits_are_the_formulas(instrument):
    s = instrument.strings
    a = 0  # A: Z0 = T / (2 L f0)
    z0 = s.tension_n[a] / (2 * s.length_m[a] * 220.0)
    v, sp = 0.1, 0.06
    beta = sp / s.length_m[a]
    lo, hi = force_limits_n(s, a, -v, sp)  # the sign of the speed does not matter
    dmu = MU_STATIC - MU_DYNAMIC
    assert hi == pytest.approx(2 * z0 * v / (dmu * beta))
    assert lo == pytest.approx(z0 ** 2 * v / (2 * WINDOW_R_OVER_Z0 * z0 * dmu * beta ** 2))
    n = 50
    for force, verdict in ((0.5 * lo, SURFACE), (np.sqrt(lo * hi), None), (2 * hi, RAUCOUS)):
        note = schelleng_note(s, 3, a, np.full(n, force), np.full(n, v), np.full(n, sp), np.ones(n, bool))
        assert note.verdict == verdict
        assert note.samples == n
    assert schelleng_note(s, 3, a, np.zeros(n), np.full(n, v), np.full(n, sp), np.zeros(n, bool)).verdict is None


# -- the command ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def short_script(tmp_path_factory) -> Path:
    """Four half-second notes on the open D, compiled with the shipped rig: about 4 s of program (no
    crossing, which would leave its note 0.15 s: see the Twinkle test)."""
    d = tmp_path_factory.mktemp("listen")
    mid = mido.MidiFile(ticks_per_beat=480)
    track = mido.MidiTrack()
    mid.tracks.append(track)
    track.append(mido.MetaMessage("set_tempo", tempo=500000))
    for pitch in (50, 50, 50, 50):
        track.append(mido.Message("note_on", note=pitch, velocity=80, time=0))
        track.append(mido.Message("note_off", note=pitch, velocity=0, time=480))
    mid.save(d / "four.mid")
    script = d / "four.script"
    script.write_text(compile_score(d / "four.mid").script, encoding="ascii")
    return script


def test_cli_writes_a_deterministic_wav_report_and_plot(short_script, tmp_path, capsys):
    outs = []
    for i in range(2):
        wav, rep = tmp_path / f"four{i}.wav", tmp_path / f"four{i}.json"
        args = ["listen", str(short_script), "-o", str(wav), "--report", str(rep)]
        if i == 0:
            args += ["--plot", str(tmp_path / "four.png")]
        assert main(args) == 0
        outs.append(wav.read_bytes())
    assert outs[0] == outs[1]
    with wave.open(io.BytesIO(outs[0])) as w:
        assert (w.getnchannels(), w.getsampwidth(), w.getframerate()) == (1, 2, 44100)
        frames = np.frombuffer(w.readframes(w.getnframes()), "<i2")
    assert np.abs(frames).max() > 1000
    report = json.loads((tmp_path / "four0.json").read_text())
    assert report["notes_heard"] == 4
    assert report["max_pitch_error"] < 0.02
    assert report["fingered_notes"] == 0
    assert (tmp_path / "four.png").read_bytes()[:4] == b"\x89PNG"
    assert "4 of 4 notes heard" in capsys.readouterr().err


def test_cli_refuses_what_is_not_a_cellocc_script_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.script"
    bad.write_text("def prog():\n  movej([0,0,0,0,0,0])\nend\n")
    out = tmp_path / "bad.wav"
    assert main(["listen", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cellocc: error: ")
    assert not out.exists()


def test_cli_play_without_an_audio_device_is_one_line(short_script, capsys):
    if Path("/dev/snd").is_dir():
        pytest.skip("this machine has an audio device")
    assert main(["listen", str(short_script), "--play"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["cellocc: error: --play: no audio device on this machine (write the WAV with -o and play it "
                   "elsewhere)"]


# -- a double stop: two strings, two pitches ----------------------------------------------------

DOUBLE_STOP = REPO / "tests" / "doublestop" / "fixtures" / "double_stop.musicxml"


def _fundamental_prominence_db(audio: np.ndarray, f_hz: float) -> float:
    """How far the spectrum (Hann window) peaks within 2 % of f_hz above its median over 50-1000 Hz [dB]."""
    spec = np.abs(np.fft.rfft(audio * np.hanning(len(audio)), 1 << 17))
    f = np.fft.rfftfreq(1 << 17, 1.0 / FS)
    near = (f > 0.98 * f_hz) & (f < 1.02 * f_hz)
    band = (f > 50.0) & (f < 1000.0)
    return float(20 * np.log10(spec[near].max() / np.median(spec[band])))


def test_a_double_stop_sounds_both_open_strings_at_their_pitch(instrument):
    from compiler.listen.render import listen
    text = compile_score(DOUBLE_STOP, CompileOptions(chords="double")).script
    result = listen(text, "double_stop.script", instrument)
    doubles = [ns for ns in result.notes if ns.double_stop is not None]
    assert [(ns.string, ns.double_stop.string) for ns in doubles] == [("A", "D"), ("D", "G"), ("D", "G")]
    for ns in doubles:
        # each string's own sound at its open pitch
        assert max(ns.pitch_errors) < 0.02, (ns.note, ns.pitch_hz, ns.double_stop.pitch_hz)
        # both heard: neither string more than 6 dB under the other in the radiated sound
        assert abs(ns.double_stop.first_rms_dbfs - ns.double_stop.rms_dbfs) < 6.0, ns.double_stop
    # and in the mix (which has the period of neither string alone) both fundamentals stand out: at
    # least 10 dB more than where a single note on another string sounds (measured 16-50 dB more)
    def prominence(ns, f_hz: float) -> float:
        a, b = (int((ns.onset_s + q * (ns.end_s - ns.onset_s)) * FS) for q in (0.25, 0.75))
        return _fundamental_prominence_db(result.audio[a:b], f_hz)

    singles = [ns for ns in result.notes if ns.double_stop is None]
    assert {ns.string for ns in singles} == {"D", "A"}
    for ns in doubles:
        for f0 in (ns.expected_hz, ns.double_stop.expected_hz):
            elsewhere = max(prominence(x, f0) for x in singles if x.expected_hz != f0)
            assert prominence(ns, f0) > elsewhere + 10.0, (ns.note, f0, prominence(ns, f0), elsewhere)
    assert result.report["max_pitch_error"] == pytest.approx(max(e for ns in result.notes for e in ns.pitch_errors),
                                                             abs=1e-5)
    json.dumps(result.report)  # the report's double-stop rows are JSON
    assert all("double_stop" in row for row in result.report["note_sounds"] if row["note"] in {1, 2, 3})


def test_hear_notes_refuses_a_double_stop_without_the_strings_tracks(instrument):
    text = compile_score(DOUBLE_STOP, CompileOptions(chords="double")).script
    header = instrument.header(text, "double_stop.script")
    controls, _ = instrument.controls(text, "double_stop.script", header)
    audio = render(controls, instrument.strings, np.ones(4))
    with pytest.raises(ValueError, match="double stop"):
        hear_notes(controls, header, audio, instrument.strings)
