"""`cellocc teach` against the emulator, the arm placed by the `emulator hold-joints` hook."""
from __future__ import annotations

import builtins

import numpy as np
import pytest
import yaml

from compiler.cli import main
from compiler.errors import RobotError
from compiler.ir.common import String
from compiler.kinematics.pose import pose_to_matrix
from compiler.kinematics.ur5e import UR5eModel
from compiler.resources import default_target
from compiler.rig import load_rig
from compiler.robot.teach import average_still_pose

from .conftest import endpoint_of


def taught_joints(rig) -> list[list[float]]:
    """Joints placing the TCP on each template pose, in teach's order (A D G C, frog then tip)."""
    model = UR5eModel.from_rig(rig.tool.tcp_pose, rig.tool.payload_kg, rig.tool.payload_cog_m)
    out = []
    for s in "ADGC":
        line = rig.strings[String(s)]
        for pose in (line.frog_pose, line.tip_pose):
            out.append(list(model.ik_near(pose_to_matrix(pose), rig.safe_joints_rad)))
    return out


def test_teach_writes_a_valid_rig_with_the_held_poses(make_emulator, rig, tmp_path, monkeypatch, capsys):
    endpoint = endpoint_of(make_emulator())
    joints = iter(taught_joints(rig))
    prompts: list[str] = []

    def place_bow(prompt: str) -> str:
        prompts.append(prompt)
        q = next(joints)
        assert endpoint.dashboard_command("emulator hold-joints " + " ".join(f"{v:.9f}" for v in q)) == "ok holding joints"
        return ""

    monkeypatch.setattr(builtins, "input", place_bow)
    out_path = tmp_path / "targets" / "my-rig.yaml"
    rc = main(["teach", "--host", endpoint.host, "--rtde-port", str(endpoint.rtde), "-o", str(out_path)])
    assert rc == 0, capsys.readouterr().err
    assert prompts[0] == "Place the bow on the A string at the frog, hold still, press Enter (q to quit): "
    assert len(prompts) == 8 and "C string at the tip" in prompts[-1]

    taught = load_rig(out_path)
    assert taught.name == "my_rig"
    for s in String:
        assert np.allclose(taught.strings[s].frog_pose, rig.strings[s].frog_pose, atol=2e-6)
        assert np.allclose(taught.strings[s].tip_pose, rig.strings[s].tip_pose, atol=2e-6)
    assert np.allclose(taught.tool.tcp_pose, rig.tool.tcp_pose, atol=1e-6)
    template = yaml.safe_load(default_target().read_text())
    assert yaml.safe_load(out_path.read_text())["crossing"] == template["crossing"]
    assert [p.name for p in out_path.parent.iterdir()] == ["my-rig.yaml"]  # no temporary file left


def test_quitting_writes_nothing(make_emulator, tmp_path, monkeypatch, capsys):
    endpoint = endpoint_of(make_emulator())
    monkeypatch.setattr(builtins, "input", lambda prompt: "q")
    out_path = tmp_path / "rig.yaml"
    rc = main(["teach", "--host", endpoint.host, "--rtde-port", str(endpoint.rtde), "-o", str(out_path)])
    assert rc == 1 and "teaching abandoned" in capsys.readouterr().err
    assert not out_path.exists()


def test_an_implausible_teaching_is_not_written(make_emulator, rig, tmp_path, monkeypatch, capsys):
    """The arm never moves between prompts: every string's frog equals its tip, which load_rig refuses."""
    endpoint = endpoint_of(make_emulator())
    monkeypatch.setattr(builtins, "input", lambda prompt: "")
    out_path = tmp_path / "rig.yaml"
    rc = main(["teach", "--host", endpoint.host, "--rtde-port", str(endpoint.rtde), "-o", str(out_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "the taught rig is not valid, not written" in err and "frog and tip are 0.0 mm apart" in err
    assert list(tmp_path.iterdir()) == []


def sample(t: float, x: float, speed: float = 0.0) -> dict:
    return {"timestamp": t, "actual_TCP_pose": (x, 0.5, 0.1, 0.0, 3.1, 0.0),
            "actual_TCP_speed": (speed, 0.0, 0.0, 0.0, 0.0, 0.0)}


def test_a_still_arm_is_averaged():
    pose = average_still_pose([sample(0.008 * i, 0.3 + 1e-5 * (i % 2)) for i in range(64)])
    assert pose == pytest.approx((0.300005, 0.5, 0.1, 0.0, 3.1, 0.0), abs=1e-6)


@pytest.mark.parametrize("samples", [
    [sample(0.008 * i, 0.3 + 0.0001 * i) for i in range(64)],  # drifting 6 mm
    [sample(0.008 * i, 0.3, speed=0.01) for i in range(64)],  # moving at 10 mm/s
])
def test_a_moving_arm_is_refused(samples):
    with pytest.raises(RobotError, match="the arm moved while being read"):
        average_still_pose(samples)
