"""`cellocc batch` on a small corpus: manifest, outputs equal to single runs, resume, bad arguments."""
from __future__ import annotations

import json
import shutil

import pytest

from compiler import __version__
from compiler.errors import CelloccError
from compiler.driver import CompileOptions, compile_score
from compiler.rig import load_rig
from compiler.resources import default_target
from compiler.sim.verify import Verifier
from compiler.batch.inputs import readable_suffixes
from compiler.batch.runner import options_key
from tests.batch.conftest import SCORES, batch, cli, single

# verify's report keys that time the run itself (they differ from run to run)
TIMING_KEYS = ("compute_s", "realtime_factor", "compute_breakdown_s")
SCORE_FILES = ("compile.json", "verify.json", "log.csv", "result.json")


def test_every_input_has_its_line_and_the_bad_ones_did_not_stop_the_others(first_run, corpus, twinkle):
    assert first_run.rc == 1, first_run.stderr
    lines = first_run.manifest()
    assert [line["path"] for line in lines] == [str(corpus / p) for p in ("a/twinkle.mid", "b/twinkle.mid",
                                                                            "broken.mid", "late.mid", "song.mxl")]
    by = first_run.by_name()
    assert sorted(by) == ["a__twinkle", "b__twinkle", "broken", "late", "song"]  # same-named files, two names
    late_single = single(str(corpus / "late.mid"))
    for name, want in (("a__twinkle", twinkle), ("b__twinkle", twinkle), ("late", late_single)):
        line = by[name]
        assert (line["status"], line["error"], line["error_kind"]) == (want.status, want.error(f"{name}.script"), None)
        r = want.report
        assert (line["notes"], line["late_notes"], line["duration_s"]) == (r["notes"], r["late_notes"],
                                                                           r["score"]["duration_s"])
        assert line["proposed_tempo_scale"] == (r["max_tempo_scale"] if r["late_notes"] else None)
        assert line["min_sounding_fraction"] == want.verify_report.get("min_sounding_fraction")
        assert line["compile_s"] > 0 and line["verify_s"] > 0 and line["cellocc_version"] == __version__
        assert sorted(p.name for p in (first_run.dataset / name).iterdir()) == sorted((f"{name}.script",) + SCORE_FILES)
    assert by["a__twinkle"]["notes"] == 42 and by["a__twinkle"]["duration_s"] == pytest.approx(24.0)
    assert by["late"]["late_notes"] > 0 and by["late"]["proposed_tempo_scale"] < 1.0  # built to be late
    broken = by["broken"]
    assert (broken["status"], broken["error_kind"]) == ("error", "input")
    with pytest.raises(CelloccError) as one:  # the line `cellocc broken.mid -o ...` prints
        compile_score(str(corpus / "broken.mid"))
    assert broken["error"] == one.value.one_line() and "truncated MIDI file" in broken["error"]
    song = by["song"]
    if ".mxl" in readable_suffixes():  # a MusicXML frontend reads it, and finds it broken
        assert (song["status"], song["error_kind"]) == ("error", "input") and "song.mxl" in song["error"]
    else:
        assert (song["status"], song["error_kind"]) == ("error", "unsupported") and ".mxl" in song["error"]
    for name in ("broken", "song"):  # a failure keeps only its line
        assert [p.name for p in (first_run.dataset / name).iterdir()] == ["result.json"]
        assert json.loads((first_run.dataset / name / "result.json").read_text()) == by[name]
    assert not (first_run.dataset / ".tmp").exists()
    s = first_run.summary()
    statuses = [twinkle.status, twinkle.status, "error", late_single.status, "error"]
    assert s["status"] == {k: statuses.count(k) for k in ("ok", "late", "verify-failed", "error")}
    assert (s["inputs"], s["done"], s["ran"], s["resumed"]) == (5, 5, 5, 0)
    assert s["notes"] == 2 * 42 + late_single.report["notes"]
    # stderr: one line per failure, in input order, then the totals
    err = first_run.stderr.strip().splitlines()
    failed = [line["path"] for line in lines if line["status"] in ("verify-failed", "error")]
    assert len(err) == len(failed) + 1 and all(p in e for p, e in zip(failed, err)), err
    assert err[-1].startswith("cellocc: batch: 5 of 5 inputs: "), err


def test_outputs_equal_single_runs(first_run, corpus):
    path = str(corpus / "a" / "twinkle.mid")
    single = compile_score(path, CompileOptions())
    folder = first_run.dataset / "a__twinkle"
    assert (folder / "a__twinkle.script").read_text() == single.script
    assert json.loads((folder / "compile.json").read_text()) == single.report
    rig = load_rig(default_target())
    report = Verifier(rig.raw, rig.path).verify(single.script, "a__twinkle.script").report
    batch_report = json.loads((folder / "verify.json").read_text())
    for key in TIMING_KEYS:
        report.pop(key), batch_report.pop(key)
    assert batch_report == report


def test_a_second_run_does_no_work_and_writes_the_same_manifest(first_run, corpus):
    before = (first_run.dataset / "manifest.jsonl").read_bytes()
    stamps = {p: p.stat().st_mtime_ns for p in first_run.dataset.rglob("*") if p.is_file() and p.parent != first_run.dataset}
    again = batch(str(corpus), "-o", str(first_run.dataset), "--jobs", "2")
    assert again.rc == 1  # the same two inputs still fail
    assert (first_run.dataset / "manifest.jsonl").read_bytes() == before
    s = again.summary()
    assert (s["ran"], s["resumed"]) == (0, 5)
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps  # no score's file was rewritten


def test_a_changed_score_or_option_is_redone(first_run, corpus, tmp_path):
    here, ds = tmp_path / "corpus", tmp_path / "ds"
    shutil.copytree(corpus, here)
    shutil.copytree(first_run.dataset, ds)
    shutil.copy(SCORES / "conductor.mid", here / "b" / "twinkle.mid")  # new content, same name
    run = batch(str(here), "-o", str(ds), "--jobs", "1")
    s = run.summary()
    assert (run.rc, s["ran"], s["resumed"]) == (1, 1, 4), run.stderr
    lines = run.by_name()
    assert lines["b__twinkle"]["notes"] != 42 and lines["a__twinkle"]["notes"] == 42
    assert lines["a__twinkle"]["path"] == str(here / "a" / "twinkle.mid")  # a resumed line says where it is now
    assert (ds / "b__twinkle" / "b__twinkle.script").read_text() != (ds / "a__twinkle" / "a__twinkle.script").read_text()
    base = {"target": None, "profile": "default", "tempo_scale": 1.0}
    assert options_key(base, "r", None) != options_key({**base, "tempo_scale": 0.9}, "r", None)
    assert options_key(base, "r", None) != options_key(base, "another rig", None)
    assert options_key(base, "r", None) != options_key(base, "r", "a bowings file")


def test_bad_arguments_exit_2_with_one_line_and_write_nothing(tmp_path):
    ds = tmp_path / "ds"
    tw = str(SCORES / "twinkle.mid")
    (tmp_path / "empty").mkdir()
    (tmp_path / "bad_rig.yaml").write_text("format_version: 2\n")  # one error for the batch, not one per score
    for args, says in (([tw], "-o DATASET/"),
                       ([str(tmp_path / "nope.mid"), "-o", str(ds)], "no such file or folder"),
                       ([tw, "-o", str(ds), "--jobs", "0"], "--jobs"),
                       ([tw, "-o", str(ds), "--timeout-s", "-1"], "--timeout-s"),
                       ([tw, "-o", str(ds), "--address", "tcp://127.0.0.1:1"], "--backend dask or ray"),
                       ([tw, "-o", str(ds), "--target", str(tmp_path / "rig.yaml")], "no such rig file"),
                       ([tw, "-o", str(ds), "--target", str(tmp_path / "bad_rig.yaml")], "bad_rig.yaml"),
                       ([str(tmp_path / "empty"), "-o", str(ds)], "no scores in this folder"),
                       ([tw, "-o", str(ds), "--backend", "spark"], "invalid choice")):
        p = cli("batch", *args)
        assert p.returncode == 2, (args, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("cellocc: error: ") and says in lines[0], (args, p.stderr)
        assert not ds.exists()


def test_a_list_file_names_scores_relative_to_itself(tmp_path):
    lst = tmp_path / "lists" / "scores.txt"
    lst.parent.mkdir()
    lst.write_text(f"# the corpus\n{SCORES / 'twinkle.mid'}\n\n../missing.mid  # not there\n")
    p = cli("batch", f"@{lst}", "-o", str(tmp_path / "ds"))
    assert p.returncode == 2
    assert p.stderr.strip() == (f"cellocc: error: {lst}:line 4: {tmp_path / 'lists' / '..' / 'missing.mid'}: "
                                "no such file or folder")
    assert not (tmp_path / "ds").exists()


def test_bad_datasets_and_list_files_are_one_line(tmp_path, capsys):
    import fcntl

    from compiler.cli import main

    tw = str(SCORES / "twinkle.mid")
    (tmp_path / "file").write_text("")
    (tmp_path / "latin1.txt").write_bytes(b"caf\xe9.mid\n")
    locked = tmp_path / "locked"
    locked.mkdir()
    with open(locked / ".lock", "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # another batch at work on it
        for argv, says in (([tw, "-o", str(tmp_path / "file")], "the dataset must be a folder"),
                           ([tw, "-o", str(locked)], "another `cellocc batch` is writing this dataset"),
                           ([f"@{tmp_path / 'latin1.txt'}", "-o", str(tmp_path / "ds")], "list file is not UTF-8 (byte 3)"),
                           ([f"@{tmp_path}", "-o", str(tmp_path / "ds")], "cannot read list file: Is a directory"),
                           ([tw, "-o", str(tmp_path / "ds"), "--memory-mb", "10"], "--memory-mb must be at least 64")):
            assert main(["batch", *argv]) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and err[0].startswith("cellocc: error: ") and says in err[0], (argv, err)
    assert sorted(p.name for p in locked.iterdir()) == [".lock"] and not (tmp_path / "ds").exists()


def test_listen_writes_the_audio_cellocc_listen_writes(tmp_path):
    """--listen renders each score's replay beside its log: the bytes `cellocc listen` writes for the same
    script, its figures in the manifest line; and the option is part of what a resume compares."""
    from compiler.frontend.midi_build import Track, build_midi

    corpus = tmp_path / "corpus"
    corpus.mkdir()
    build_midi([Track("cello", ((0, 1.0, 50), (1.0, 1.0, 50)))]).save(corpus / "two.mid")
    run = batch(str(corpus), "-o", str(tmp_path / "ds"), "--jobs", "1", "--listen", "-q")
    line = run.by_name()["two"]
    assert run.rc == 0 and line["status"] == "ok", run.stderr
    assert line["notes_heard"] == 2 and line["max_pitch_error"] < 0.02
    folder = tmp_path / "ds" / "two"
    wav = tmp_path / "single.wav"
    p = cli("listen", str(folder / "two.script"), "-o", str(wav), "-q")
    assert p.returncode == 0, p.stderr
    assert (folder / "audio.wav").read_bytes() == wav.read_bytes()
    plain = batch(str(corpus), "-o", str(tmp_path / "ds"), "--jobs", "1", "-q")  # without --listen: redone
    assert plain.rc == 0 and plain.by_name()["two"]["options_key"] != line["options_key"]


def test_musicxml_scores_are_batched_with_their_part(tmp_path):
    """The shipped MusicXML part compiles in a batch as it does alone; --part reaches the frontend (a part
    the file does not have is that score's one-line error, not the batch's)."""
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    shutil.copy(SCORES / "twinkle_bowed.musicxml", corpus / "bowed.musicxml")
    run = batch(str(corpus), "-o", str(tmp_path / "ds"), "--jobs", "1", "-q")
    line = run.by_name()["bowed"]
    assert line["status"] in ("ok", "late") and line["notes"] == compile_score(
        str(SCORES / "twinkle_bowed.musicxml")).report["notes"], run.stderr
    bad = batch(str(corpus), "-o", str(tmp_path / "ds2"), "--jobs", "1", "--part", "9", "-q")
    line = bad.by_name()["bowed"]
    assert bad.rc == 1 and line["status"] == "error" and "part" in line["error"] and "\n" not in line["error"]


def test_the_dispatch_estimate_counts_the_notes_the_compile_plays(first_run, corpus, tmp_path):
    """The longest scores are dispatched first by estimated_notes: for MIDI it is the notes the compile
    plays (the conductor étude: its cello track, not the conductor's or the drums'); for MusicXML the
    written notes (the bowed Twinkle writes 18, its repeat plays 28); a file no reader reads is 0."""
    from compiler.batch.inputs import estimated_notes

    for line in first_run.manifest():
        if line["status"] != "error":
            assert estimated_notes(line["path"]) == line["notes"], line["path"]
    assert [estimated_notes(str(corpus / n)) for n in ("broken.mid", "song.mxl")] == [0, 0]
    assert estimated_notes(str(SCORES / "conductor.mid")) == compile_score(str(SCORES / "conductor.mid")).report["notes"]
    written = (SCORES / "twinkle_bowed.musicxml").read_text().count("<note>")
    assert estimated_notes(str(SCORES / "twinkle_bowed.musicxml")) == written == 18
