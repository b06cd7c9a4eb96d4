"""verify judges each note's bowing against Schelleng's window (compiler.schelleng): warnings, not failures."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from compiler.cli import main
from compiler.schelleng import RAUCOUS, SURFACE, StringConstants, force_limits_n
from compiler.contact_force import ContactModel
from compiler.frontend.midi_build import Track, build_midi
from compiler.sim.cello_geometry import STRING_NAMES

REPO = Path(__file__).resolve().parents[2]


def test_every_note_is_judged_by_schellengs_formulas(verifier, twinkle_script):
    r = verifier.verify(twinkle_script, "t.script").report
    strings = StringConstants.from_contact(ContactModel.from_rig_dict(verifier.rig_dict))
    judged = [n for n in r["note_results"] if n["schelleng"]]
    assert len(judged) == r["notes"]
    for n in judged:
        lo, hi = force_limits_n(strings, STRING_NAMES.index(n["strings"][0]), n["bow_speed_m_s"]["median"],
                                n["sounding_point_m"])
        # the report rounds the median speed to 0.1 mm/s: the limits are recomputed from it within that
        assert n["schelleng"]["force_min_n"] == pytest.approx(float(lo), rel=2e-3)
        assert n["schelleng"]["force_max_n"] == pytest.approx(float(hi), rel=2e-3)
        f, sch = n["force_n"]["median"], n["schelleng"]
        assert sch["verdict"] == (SURFACE if f < sch["force_min_n"] else RAUCOUS if f > sch["force_max_n"] else None)
    assert set(r["schelleng"]) == {SURFACE, RAUCOUS}


def _rig_with_force(tmp_path: Path, force_n: float) -> Path:
    rig = yaml.safe_load((REPO / "targets" / "ur5e_cello.yaml").read_text())
    rig["contact"] = {**rig.get("contact", {}), "default_force_n": force_n}
    out = tmp_path / f"rig_{force_n:g}.yaml"
    out.write_text(yaml.safe_dump(rig))
    return out


def test_too_little_force_is_surface_sound_and_still_verifies(tmp_path, capsys):
    """One 2 s note on D at 0.35 N (inside the rig's 0.3-6 N window, so it sounds by verify's rule) lies
    below Schelleng's F_min at its speed and sounding point: a warning, not a failure. The paper
    profile bows with the rig's one default force (the dynamics pass keeps every level in the window)."""
    mid = tmp_path / "d.mid"
    build_midi([Track("cello", ((0.0, 2.0, 50),))]).save(str(mid))
    rig, script = _rig_with_force(tmp_path, 0.35), tmp_path / "d.script"
    assert main([str(mid), "-o", str(script), "--target", str(rig), "--profile", "paper", "-q"]) == 0
    capsys.readouterr()
    assert main(["verify", str(script), "--target", str(rig)]) == 0
    out = capsys.readouterr().out
    assert f"(note 0): warning: {SURFACE}: " in out and " N on D at " in out, out


def test_the_verdict_follows_the_median_force():
    """Above F_max raucous, below F_min surface sound, between them none (the verdict rule itself)."""
    from compiler.sim.verify import NoteSound, Spread, _schelleng

    strings = StringConstants.from_contact(ContactModel.default())
    lo, hi = (float(x) for x in force_limits_n(strings, 1, 0.1, 0.06))
    verdicts = []
    for f in (0.5 * lo, 0.5 * (lo + hi), 2.0 * hi):
        snd = NoteSound(index=0, strings=("D",), sounding_s=1.0, sounding_fraction=1.0, contact_fraction=1.0,
                        first_sounding_s=0.0, last_sounding_s=1.0, force_n=Spread(f, f, f),
                        bow_speed_m_s=Spread(0.1, 0.1, 0.1), sounding_point_m=0.06, why_silent="")
        verdicts.append(_schelleng(strings, "D", snd)["verdict"])
    assert verdicts == [SURFACE, None, RAUCOUS]
