"""Rig files that must be refused, each in one line naming the key: hostile YAML, keys the
schema does not know, limits beyond what the named robot can do, a cello frame that is not
rigid, waypoints the arm cannot hold. Every input is written here."""
from __future__ import annotations

import copy
import random
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from compiler.cli import main
from compiler.errors import RigError
from compiler.ir.common import String
from compiler.kinematics import ur_ik
from compiler.kinematics.pose import matrix_to_pose, pose_to_matrix
from compiler.rig import MAX_DEPTH, MAX_NODES, MAX_RIG_BYTES, SCHEMA, load_rig, rig_from_dict
from compiler import strict_yaml
from compiler.errors import MAX_QUOTED_CHARS, quoted as quote
from compiler.strict_yaml import MAX_SCALAR_CHARS

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "targets" / "ur5e_cello.yaml"
TEXT = RIG.read_text()
DATA = yaml.safe_load(TEXT)
# The longest message a rig error may print: the path, the key, a quoted value and the advice.
MAX_MESSAGE_CHARS = 2 * MAX_QUOTED_CHARS + 300


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    return path


def edited(tmp_path: Path, edit) -> Path:
    data = copy.deepcopy(DATA)
    edit(data)
    return write(tmp_path, yaml.safe_dump(data, sort_keys=False))


def refused(path: Path, match: str) -> str:
    with pytest.raises(RigError, match=match) as info:
        load_rig(path)
    line = info.value.one_line()
    assert "\n" not in line and len(line) <= MAX_MESSAGE_CHARS + len(str(path)), line
    assert info.value.path == str(path)
    return line


def test_the_shipped_rig_loads_and_the_schema_bounds_the_nesting():
    rig = load_rig(RIG)
    assert rig.name == "ur5e_cello_reference"
    assert MAX_DEPTH == 5  # root, cello, strings, A, bowing_point_m
    # 479 before the contact section, 541 before fermata_factor, 543 before unmarked, jerk, controller,
    # double_stop_tolerance_s, crossing_force_n and dynamics
    assert MAX_NODES == 4 * 657
    assert set(DATA) <= set(SCHEMA.fields)


# -- the YAML itself --------------------------------------------------------------------------

def test_an_alias_bomb_is_refused_at_its_first_anchor(tmp_path):
    bomb = ['lol0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    bomb += [f"lol{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 10)]
    text = TEXT.replace("description: >-", "description: *a9\nold_description: >-", 1)
    line = refused(write(tmp_path, "\n".join(bomb) + "\n" + text), r"line 1, column 7: anchor &a0 : anchors are not")
    assert "remove it" in line


def test_an_alias_alone_is_refused(tmp_path):
    text = TEXT.replace("name: ur5e_cello_reference", "name: *other", 1)
    refused(write(tmp_path, text), r"line 5, column 7: alias \*other : aliases are not allowed here")


def test_a_merge_key_is_refused(tmp_path):
    text = TEXT.replace("tool:\n", "tool:\n  <<: {payload_kg: 1.0}\n", 1)
    refused(write(tmp_path, text), "merge key << : not allowed here")


@pytest.mark.parametrize("style", ["flow", "block"])
def test_5000_deep_nesting_is_one_line(tmp_path, style):
    if style == "flow":
        deep = "[" * 5000 + "]" * 5000
        text = TEXT.replace("name: ur5e_cello_reference", f"name: {deep}", 1)
        refused(write(tmp_path, text), "nest")  # libyaml stops first at its own limit of 1000
    else:
        deep = "- " * 5000 + "x"  # block sequences, one in the other, on one line
        text = TEXT.replace("name: ur5e_cello_reference", f"name:\n  {deep}", 1)
        refused(write(tmp_path, text), rf"line 6, column \d+: nested {MAX_DEPTH + 1} levels deep; this file has at "
                                       rf"most {MAX_DEPTH}")


def test_a_5000_digit_integer_is_one_line(tmp_path):
    text = TEXT.replace("highest_pitch: 83", "highest_pitch: " + "9" * 5000, 1)
    line = refused(write(tmp_path, text), r"line \d+, column 18: an integer of 5000 digits; at most 20")
    assert "9" * 30 not in line


@pytest.mark.parametrize("literal, value", [(".inf", "inf"), ("-.inf", "-inf"), (".nan", "nan"), ("1.0e+999", "inf")])
def test_non_finite_numbers_are_refused(tmp_path, literal, value):
    text = TEXT.replace("tcp_speed_max_m_s: 1.0", f"tcp_speed_max_m_s: {literal}", 1)
    refused(write(tmp_path, text), rf"'robot.tcp_speed_max_m_s' must be finite, got {value}$")
    text = TEXT.replace("payload_cog_m: [0.050, -0.008, 0.024]", f"payload_cog_m: [0.050, {literal}, 0.024]", 1)
    refused(write(tmp_path, text), rf"'tool.payload_cog_m' must hold 3 finite numbers, got \[0.05, {value}, 0.024\]")


def test_a_long_text_is_refused_with_its_start_quoted(tmp_path):
    text = TEXT.replace("name: ur5e_cello_reference", "name: " + "x" * 5000, 1)
    line = refused(write(tmp_path, text), f"a value of 5000 characters .*; at most {MAX_SCALAR_CHARS}")
    assert "'" + "x" * (MAX_QUOTED_CHARS - 1) + "..." in line and "x" * MAX_QUOTED_CHARS not in line


def test_a_file_too_large_for_a_rig_is_not_parsed(tmp_path):
    text = TEXT + "# " + "x" * MAX_RIG_BYTES + "\n"
    refused(write(tmp_path, text), "larger than 256 KiB: not a rig file")


def test_a_long_list_is_quoted_in_200_characters(tmp_path):
    # the 5 MB error line: a value far too long for its key, quoted whole
    text = TEXT.replace("payload_cog_m: [0.050, -0.008, 0.024]",
                        "payload_cog_m: [" + ", ".join(["0.5"] * 1000) + "]", 1)
    refused(write(tmp_path, text), r"'tool.payload_cog_m' must be a list of 3 numbers, got \[0.5, 0.5")


def test_more_values_than_a_rig_holds_are_not_composed(tmp_path):
    text = TEXT.replace("payload_cog_m: [0.050, -0.008, 0.024]",
                        "payload_cog_m: [" + ", ".join(["0.5"] * 40_000) + "]", 1)
    refused(write(tmp_path, text), rf"line 43, column \d+: more than {MAX_NODES} keys and values; this file has far "
                                   rf"fewer")


def test_a_duplicate_key_names_both_lines(tmp_path):
    text = TEXT.replace("safe_joints_rad:", "name: again\nsafe_joints_rad:", 1)
    second = text.splitlines().index("name: again") + 1
    refused(write(tmp_path, text), rf"duplicate key 'name' \(lines 5 and {second}\); keep one")


def test_a_duplicate_key_in_a_section_is_refused(tmp_path):
    text = TEXT.replace("  payload_kg: 0.26\n", "  payload_kg: 0.26\n  payload_kg: 4.0\n", 1)
    refused(write(tmp_path, text), r"duplicate key 'payload_kg' \(lines \d+ and \d+\)")


def test_text_that_is_not_yaml_says_where(tmp_path):
    refused(write(tmp_path, TEXT.replace("safe_joints_rad: [", "safe_joints_rad: [[", 1)),
            r"not valid YAML at line \d+, column \d+")


def test_quote_cuts_long_values():
    assert quote("ab") == "'ab'"
    assert quote("x" * 10_000).endswith("... (10002 characters)") and len(quote("x" * 10_000)) < MAX_QUOTED_CHARS + 30
    assert quote(np.arange(3.0)) == "[0.0, 1.0, 2.0]"
    assert quote(10 ** 5000) == "<too long to show>"  # repr refuses ints of more than 4,300 digits


# -- the schema -------------------------------------------------------------------------------

@pytest.mark.parametrize("edit, message", [
    (lambda d: d["robot"].__setitem__("joint_speed_max", [1.0] * 6),
     r"unknown key 'robot.joint_speed_max'; did you mean 'robot.joint_speed_max_rad_s'\?"),
    (lambda d: d.__setitem__("crosing", {}), r"unknown key 'crosing'; did you mean 'crossing'\?"),
    (lambda d: d["cello"]["solids"].__setitem__("lower_bot", {}), r"did you mean 'cello.solids.lower_bout'\?"),
    (lambda d: d.__setitem__("zzz", 1), r"unknown key 'zzz'; known keys: format_version, name, description, robot"),
    (lambda d: d["robot"].pop("model"), r"missing key 'robot.model'"),
    (lambda d: d.pop("format_version"), r"missing key 'format_version'"),
    (lambda d: d.__setitem__("format_version", 99), r"'format_version' = 99; valid: 1"),
    (lambda d: d.__setitem__("format_version", "1"), r"'format_version' must be an integer, got '1'"),
    (lambda d: d["robot"].__setitem__("model", "ur10e"), r"'robot.model' = 'ur10e'; valid: ur5e"),
    (lambda d: d.__setitem__("robot", [1, 2]), r"'robot' must be a mapping of model, joint_position_min_rad"),
    (lambda d: d["bowing"].__setitem__("highest_pitch", 83.5), r"'bowing.highest_pitch' must be an integer"),
    (lambda d: d["bowing"].__setitem__("orientation", "sideways"), r"valid: interpolate, hold_frog"),
    (lambda d: d["rests"].__setitem__("lift_time_s", 9.0), r"'rests.lift_time_s' = 9.0 is outside \[0.01, 5.0\]"),
    (lambda d: d["tool"].__setitem__("tcp_pose", [0.0] * 5), r"'tool.tcp_pose' must be a list of 6 numbers, got \[0.0, 0.0"),
    (lambda d: d["cello"].__setitem__("T_base_cello", [[1, 0, 0, 0] for _ in range(3)]), r"'cello.T_base_cello' must be 4 lists of 4 numbers, got \[\[1, 0, 0, 0\], "),
    (lambda d: d["cello"]["solids"]["bridge"].__setitem__("half_m", [0.1, 0.0, 0.1]),
     r"'cello.solids.bridge.half_m' = \[0.1, 0.0, 0.1\] must be positive"),
])
def test_schema_violations_name_the_key(tmp_path, edit, message):
    refused(edited(tmp_path, edit), message)


def test_numbers_too_large_for_a_float_are_refused_in_a_dict():
    # what the YAML loader caps (20 digits) rig_from_dict refuses too: verify builds rigs from dicts
    for key, value, message in [("max_notes", 10 ** 400, "'score_limits.max_notes' must be finite, got 1000"),
                                ("max_note_s", 10 ** 400, "'score_limits.max_note_s' must be finite, got 1000")]:
        data = copy.deepcopy(DATA)
        data["score_limits"] = {key: value}
        with pytest.raises(RigError, match=message):
            rig_from_dict(data)
    data = copy.deepcopy(DATA)
    data["tool"]["payload_cog_m"] = [0.0, 10 ** 400, 0.0]
    with pytest.raises(RigError, match=r"'tool.payload_cog_m' must hold 3 finite numbers, got \[0.0, 1000"):
        rig_from_dict(data)


def test_a_key_that_is_not_text_is_unknown():
    data = copy.deepcopy(DATA)
    data["robot"][1] = 2
    with pytest.raises(RigError, match=r"unknown key 'robot.1'"):
        rig_from_dict(data)


def test_score_limits_are_accepted_with_exactly_their_keys(tmp_path):
    limits = {"max_note_s": 60, "max_program_s": 7200.0, "max_notes": 20000}
    assert load_rig(edited(tmp_path, lambda d: d.__setitem__("score_limits", limits))).name
    assert load_rig(edited(tmp_path, lambda d: d.__setitem__("score_limits", {"max_notes": 5}))).name
    for bad, message in [({**limits, "max_note_sec": 1}, r"did you mean 'score_limits.max_note_s'\?"),
                         ({"max_notes": 1.5}, "'score_limits.max_notes' must be an integer"),
                         ({"max_note_s": -1}, r"'score_limits.max_note_s' = -1 is outside \[0.1, 3600.0\]"),
                         ({"max_notes": 10 ** 7}, r"'score_limits.max_notes' = 10000000 is outside \[1, 1000000\]"),
                         ({"max_program_s": ".inf"}, "'score_limits.max_program_s' must be a number, got '.inf'"),
                         ({"max_program_s": float("inf")}, "'score_limits.max_program_s' must be finite, got inf")]:
        refused(edited(tmp_path, lambda d: d.__setitem__("score_limits", bad)), message)


# -- the robot it names -----------------------------------------------------------------------

@pytest.mark.parametrize("edit, message", [
    (lambda d: d["robot"].__setitem__("joint_position_min_rad", [-100.0] * 6),
     r"'robot.joint_position_min_rad' joint 1 \(shoulder_pan\) = -100 is below what a UR5e can do: -6.283185 "
     r"\(UR5e user manual v5.8"),
    (lambda d: d["robot"].__setitem__("joint_position_max_rad", [100.0] * 6),
     r"'robot.joint_position_max_rad' joint 1 \(shoulder_pan\) = 100 exceeds what a UR5e can do: 6.283185"),
    (lambda d: d["robot"].__setitem__("joint_position_max_rad", [6.283185] * 6),
     r"'robot.joint_position_max_rad' joint 3 \(elbow\) = 6.283185 exceeds what a UR5e can do: 3.141593"),
    (lambda d: d["robot"]["joint_speed_max_rad_s"].__setitem__(5, 3.2),
     r"'robot.joint_speed_max_rad_s' joint 6 \(wrist_3\) = 3.2 exceeds what a UR5e can do: 3.141593"),
    (lambda d: d["robot"].__setitem__("joint_accel_max_rad_s2", [41.0] * 6),
     r"joint 1 \(shoulder_pan\) = 41 exceeds what a UR5e can do: 40 .*ur_rtde's input check"),
    (lambda d: d["robot"]["joint_torque_max_n_m"].__setitem__(3, 29.0),
     r"'robot.joint_torque_max_n_m' joint 4 \(wrist_1\) = 29 exceeds what a UR5e can do: 28"),
    (lambda d: d["robot"].__setitem__("tcp_speed_max_m_s", 2.0), r"'robot.tcp_speed_max_m_s' = 2 exceeds .*: 1 "),
    (lambda d: d["robot"].__setitem__("approach_speed_rad_s", 3.5), r"'robot.approach_speed_rad_s' = 3.5 exceeds"),
    (lambda d: d["robot"].__setitem__("approach_accel_rad_s2", 50.0), r"'robot.approach_accel_rad_s2' = 50 exceeds"),
    (lambda d: d["tool"].__setitem__("payload_kg", 6.0), r"'tool.payload_kg' = 6 exceeds what a UR5e can do: 5"),
])
def test_limits_beyond_the_robots_published_ones_are_refused(tmp_path, edit, message):
    refused(edited(tmp_path, edit), message)


def test_the_published_figures_written_with_six_decimals_are_accepted(tmp_path):
    rig = load_rig(RIG)  # 3.141593 > π by 3.5e-7: the shipped rig's elbow and speeds
    assert rig.limits.joint_position_max_rad[2] == 3.141593
    assert rig.limits.joint_speed_max_rad_s.max() == 3.141593


# -- the cello frame --------------------------------------------------------------------------

def _with_T(edit_T):
    def edit(d):
        T = np.array(d["cello"]["T_base_cello"], dtype=float)
        d["cello"]["T_base_cello"] = edit_T(T).tolist()
    return edit


@pytest.mark.parametrize("edit_T, message", [
    (lambda T: T @ np.diag([1.01, 1.0, 1.0, 1.0]),
     r"'cello.T_base_cello' is not a rigid transform: its rotation is 0.02 off orthonormal \(at most 1e-06\)"),
    (lambda T: T @ np.diag([1.0, 1.0, -1.0, 1.0]),
     r"its rotation has determinant -1, not \+1 \(a reflection\)"),
    (lambda T: np.vstack([T[:3], [0.0, 0.0, 0.0, 2.0]]), r"must end with the row \[0, 0, 0, 1\], got \[0.0, 0.0, 0.0, 2.0\]"),
    (lambda T: T + np.diag([1e-5, 0.0, 0.0, 0.0]), r"\de-05 off orthonormal \(at most 1e-06\)"),
])
def test_a_cello_frame_that_is_not_rigid_is_refused(tmp_path, edit_T, message):
    line = refused(edited(tmp_path, _with_T(edit_T)), message)
    assert "refit it with 'cellocc rig check --write'" in line


def test_a_rig_without_a_cello_section_still_loads(tmp_path):
    assert load_rig(edited(tmp_path, lambda d: d.pop("cello"))).name


# -- reach ------------------------------------------------------------------------------------

def _T_flange_tcp() -> np.ndarray:
    return pose_to_matrix(np.array(DATA["tool"]["tcp_pose"], dtype=float))


def _tip_at_joints(q: np.ndarray) -> list[float]:
    return matrix_to_pose(ur_ik.fk_flange(q) @ _T_flange_tcp()).tolist()


def test_an_unreachable_c_tip_is_refused_at_load(tmp_path, capsys, midi):
    def far(d):
        d["strings"]["C"]["tip"][0] += 1.5
    rig = edited(tmp_path, far)
    refused(rig, r"'strings.C.tip' is out of the arm's reach \(no inverse kinematics solution\); re-teach it")
    # a score on the D string alone (the C string is never used) is refused too, in one line
    out = tmp_path / "d.script"
    assert main([str(midi([(0, 1, 50), (1, 1, 52)])), "--target", str(rig), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cellocc: error: ") and err.count("\n") == 1 and "strings.C.tip" in err
    assert not out.exists()


def test_a_waypoint_near_the_elbow_singularity_is_refused(tmp_path):
    # the C frog's joints with the elbow almost straight, wrist 1 turned so the tool keeps its rotation
    T = pose_to_matrix(np.array(DATA["strings"]["C"]["frog"], dtype=float)) @ np.linalg.inv(_T_flange_tcp())
    raw, valid = ur_ik.ik_flange(T[None], 0.0)
    q = raw[0][valid[0]][np.argmin(np.sum((raw[0][valid[0]] - DATA["safe_joints_rad"]) ** 2, -1))]
    q_bad = q.copy()
    q_bad[2], q_bad[3] = 0.02, q[3] + q[2] - 0.02
    assert ur_ik.manipulability_batch(q_bad) < ur_ik.MANIPULABILITY_MIN_M3

    def straight(d):
        d["strings"]["C"]["tip"] = _tip_at_joints(q_bad)
    refused(edited(tmp_path, straight), r"'strings.C.tip' is near a singularity: manipulability 0.00\d+ m\^3 < 0.01")


def test_a_waypoint_at_a_joint_limit_is_refused(tmp_path):
    # the base may turn only 0.02 rad past the A frog's base angle (the largest of the eight)
    rig = load_rig(RIG)
    T = pose_to_matrix(rig.strings[String.A].frog_pose) @ np.linalg.inv(_T_flange_tcp())
    raw, valid = ur_ik.ik_flange(T[None], 0.0)
    q = raw[0][valid[0]][np.argmin(np.sum((raw[0][valid[0]] - rig.safe_joints_rad) ** 2, -1))]

    def narrow(d):
        d["robot"]["joint_position_min_rad"][0] = -3.2
        d["robot"]["joint_position_max_rad"][0] = float(q[0]) + 0.02
    line = refused(edited(tmp_path, narrow), r"'strings.A.frog': no inverse kinematics solution keeps every "
                                             r"joint 0.05 rad inside robot.joint_position_min_rad/max_rad")
    assert "widen the limits" in line


@pytest.mark.parametrize("libyaml", [True, False], ids=["libyaml", "pyyaml"])
@pytest.mark.parametrize("text, line, message", [
    ('a: &x [1, 2]\nb: *x\n', 1, "anchor &x : anchors are not allowed here"),
    ('a: 1\nb: *x\n', 2, r"alias \*x : aliases are not allowed here"),
    ('a: 1\nb:\n  c: 1\n  c: 2\n', 4, r"duplicate key 'c' \(lines 3 and 4\)"),
    ('a: {<<: 1}\n', 1, "merge key << : not allowed here"),
    ('a:\n  ' + '- ' * 5000 + 'x\n', 2, "nested 3 levels deep; this file has at most 2"),
    ('a: ' + '9' * 5000 + '\n', 1, "an integer of 5000 digits; at most 20"),
    ('a: -1' + '_000' * 7 + '\n', 1, "an integer of 22 digits; at most 20"),
    ('a: "' + 'x' * 2000 + '"\n', 1, "a value of 2000 characters"),
    ('[' + ', '.join(['1'] * 200) + ']\n', 1, "more than 100 keys and values"),
])
def test_the_strict_loader_refuses_at_the_line(libyaml, text, line, message):
    with pytest.raises(strict_yaml.YamlRefused, match=message) as info:
        strict_yaml.load(text, max_depth=2, max_nodes=100, libyaml=libyaml)
    assert info.value.line == line


@pytest.mark.parametrize("libyaml", [True, False], ids=["libyaml", "pyyaml"])
def test_both_parsers_read_the_shipped_rig_alike(libyaml):
    assert strict_yaml.load(TEXT, max_depth=MAX_DEPTH, max_nodes=MAX_NODES, libyaml=libyaml) == DATA
    # PyYAML's parser nests flow collections without limit; the depth cap stops it
    with pytest.raises(strict_yaml.YamlRefused, match="nested 3 levels deep"):
        strict_yaml.load("a: " + "[" * 5000 + "]" * 5000, max_depth=2, max_nodes=100, libyaml=False)


def test_teach_reads_its_template_with_the_same_loader(tmp_path):
    from compiler.robot.teach import write_rig

    template = tmp_path / "template.yaml"
    template.write_text('a: &a ["lol", "lol"]\nb: [*a, *a]\n' + TEXT)
    out = tmp_path / "out.yaml"
    with pytest.raises(RigError, match=r"cannot read the template rig: line 1, column 4: anchor &a : anchors") as info:
        write_rig(template, out, {}, None, "robot")
    assert info.value.path == str(template) and not out.exists()
    template.write_text("- just\n- a list\n")
    with pytest.raises(RigError, match="cannot read the template rig: it has no 'tool:' section"):
        write_rig(template, out, {}, None, "robot")


# -- fuzz -------------------------------------------------------------------------------------

_FUZZ_TOKENS = ("&a ", "*a", "<<: ", "[", "]", "{", "}", ": ", "- ", "'", '"', "\t", ".inf", ".nan", "9" * 30, "~",
                "!!binary ", "!!python/object:os.system ", "? ", "---\n", "\x00", "\ufeff", "0x1F", "2026-01-01",
                "yes", "null", "\n")


def _mutant(rng, text: str) -> str:
    lines = text.splitlines(keepends=True)
    for _ in range(rng.randint(1, 4)):
        i = rng.randrange(len(lines))
        op, line = rng.randrange(5), lines[i]
        j = rng.randrange(len(line) + 1)
        if op == 0:
            del lines[i]
        elif op == 1:
            lines.insert(i, lines[rng.randrange(len(lines))])
        elif op == 2:
            lines[i] = line[:j] + rng.choice(_FUZZ_TOKENS) + line[j:]
        elif op == 3:
            lines[i] = line[:j] + line[j + rng.randint(1, 5):]
        else:
            lines[i] = re.sub(r"-?\d+\.\d+", lambda m: rng.choice(["1e300", "-7.0", "100.0", "0.0", m.group(0)]), line)
    return "".join(lines)


def test_200_mutants_of_the_shipped_rig_load_or_fail_in_one_line(tmp_path):
    rng = random.Random(20261217)
    outcomes = {"loaded": 0, "refused": 0}
    for _ in range(200):
        path = write(tmp_path, _mutant(rng, TEXT))
        try:
            load_rig(path)
            outcomes["loaded"] += 1
        except RigError as exc:  # anything else fails the test with its traceback
            line = exc.one_line()
            assert "\n" not in line and len(line) <= MAX_MESSAGE_CHARS + len(str(path)), line
            outcomes["refused"] += 1
    assert outcomes["refused"] >= 100, outcomes  # the mutator does break most rigs
