"""The rig fit: the stored `cello:` section has the fit's property and is what a fresh fit gives."""
import numpy as np
import pytest
import yaml

from compiler.errors import RigError
from compiler.sim.rigcheck import CONTACT_TOLERANCE_M, NEIGHBOUR_CLEARANCE_M, check_rig
from compiler.sim.rigfit import cello_section, fit_rig, write_cello_section
from tests.sim.conftest import RIG_PATH


@pytest.fixture(scope="module")
def check(rig):
    return check_rig(rig)


def test_stored_section_puts_the_hair_on_each_waypoints_string(check):
    assert np.abs(check.contact_residual_m).max() <= CONTACT_TOLERANCE_M


def test_stored_section_clears_the_neighbours(check):
    assert check.neighbour_clearance_m.min() >= NEIGHBOUR_CLEARANCE_M
    assert check.ok


def test_fresh_fit_reproduces_the_stored_section(rig, check):
    bare = {k: v for k, v in rig.items() if k != "cello"}
    fresh = cello_section(bare, check.fit)
    stored = rig["cello"]
    for key in ("frog_tcp_m", "tip_tcp_m", "normal_tcp"):
        assert np.allclose(fresh["hair"][key], stored["hair"][key], atol=1e-5), key
    for s in "ADGC":
        for key in ("bowing_point_m", "bridge_m", "nut_m"):
            assert np.allclose(fresh["strings"][s][key], stored["strings"][s][key], atol=1e-5), (s, key)


def test_bow_axis_agrees_across_strings(check):
    f = check.fit
    assert f.axis_per_string_tcp.shape == (4, 3)
    assert f.axis_spread_deg < 10.0
    # Crossed at right angles and roughly parallel: every string ~perpendicular to the hair.
    assert np.all((f.spacing_m > 0.012) & (f.spacing_m < 0.030))


def test_write_section_appends_once_and_keeps_the_rest(tmp_path, rig):
    original = RIG_PATH.read_text()
    head = original[: original.index("# --- fitted geometry")]
    path = tmp_path / "rig.yaml"
    path.write_text(head)
    bare = yaml.safe_load(head)
    fit = fit_rig(bare)
    write_cello_section(path, bare, fit)
    once = path.read_text()
    write_cello_section(path, bare, fit)
    assert path.read_text() == once
    assert once.startswith(head.rstrip("\n"))
    assert once.count("\ncello:") == 1
    assert yaml.safe_load(once)["cello"]["strings"]["A"]["gauge_m"] == pytest.approx(0.0008)


def test_fit_needs_the_taught_waypoints(rig):
    with pytest.raises(RigError, match="frog and tip"):
        fit_rig({k: v for k, v in rig.items() if k != "strings"})
