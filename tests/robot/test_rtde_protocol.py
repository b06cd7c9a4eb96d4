"""RTDE v2 framing against hand-written golden bytes (uint16 size incl. header, uint8 type, payload; big-endian)."""
from __future__ import annotations

import pytest

from compiler.errors import RobotError
from compiler.robot import rtde_protocol as rp

MT = rp.MessageType


def b(hexdump: str) -> bytes:
    """Bytes from a hexdump with `#` comments and spaces."""
    return bytes.fromhex("".join(line.split("#")[0] for line in hexdump.splitlines()))


GOLDEN = [
    ("request_protocol_version", rp.request_protocol_version(2), b("""
        0005 56     # size 5, 'V'
        0002        # protocol version 2""")),
    ("protocol_version_reply", rp.protocol_version_reply(True), b("""
        0004 56 01  # size 4, 'V', accepted""")),
    ("get_urcontrol_version", rp.get_urcontrol_version(), b("0003 76  # size 3, 'v'")),
    ("urcontrol_version_reply", rp.urcontrol_version_reply((5, 15, 0, 7)), b("""
        0013 76     # size 19, 'v'
        00000005 0000000f 00000000 00000007  # major 5, minor 15, bugfix 0, build 7""")),
    ("setup_outputs", rp.setup_outputs(500.0, ("timestamp", "actual_q")), b("""
        001d 4f                  # size 29, 'O'
        407f400000000000         # frequency 500.0 (double)
        74696d657374616d70 2c 61637475616c5f71   # 'timestamp' ',' 'actual_q'""")),
    ("setup_outputs_reply", rp.setup_reply(MT.CONTROL_PACKAGE_SETUP_OUTPUTS, 1, ("DOUBLE", "NOT_FOUND")), b("""
        0014 4f 01               # size 20, 'O', recipe 1
        444f55424c45 2c 4e4f545f464f554e44   # 'DOUBLE' ',' 'NOT_FOUND'""")),
    ("setup_inputs", rp.setup_inputs(("input_int_register_24",)), b("""
        0018 49                  # size 24, 'I'
        696e7075745f696e745f72656769737465725f3234   # 'input_int_register_24'""")),
    ("setup_inputs_reply", rp.setup_reply(MT.CONTROL_PACKAGE_SETUP_INPUTS, 2, ("IN_USE",)), b("""
        000a 49 02 494e5f555345   # size 10, 'I', recipe 2, 'IN_USE'""")),
    ("start", rp.start(), b("0003 53  # 'S'")),
    ("start_reply", rp.success_reply(MT.CONTROL_PACKAGE_START, True), b("0004 53 01")),
    ("pause", rp.pause(), b("0003 50  # 'P'")),
    ("pause_reply", rp.success_reply(MT.CONTROL_PACKAGE_PAUSE, False), b("0004 50 00")),
    ("text_message", rp.text_message("hi", "Controller", rp.MessageLevel.ERROR), b("""
        0012 4d                  # size 18, 'M'
        02 6869                  # message length 2, 'hi'
        0a 436f6e74726f6c6c6572  # source length 10, 'Controller'
        01                       # level 1 = error""")),
]


@pytest.mark.parametrize("name,encoded,golden", GOLDEN, ids=[g[0] for g in GOLDEN])
def test_encoding_matches_golden_bytes(name, encoded, golden):
    assert encoded == golden


def test_data_package_round_trip_against_golden_bytes():
    recipe = rp.Recipe(1, ("timestamp", "output_int_register_24", "actual_q"), ("DOUBLE", "INT32", "VECTOR6D"))
    values = {"timestamp": 1.5, "output_int_register_24": -1, "actual_q": (0.0, 0.5, 0.0, 0.0, 0.0, -2.0)}
    golden = b("""
        0040 55                  # size 64, 'U'
        01                       # recipe 1
        3ff8000000000000         # timestamp 1.5
        ffffffff                 # register -1 (int32)
        0000000000000000 3fe0000000000000 0000000000000000
        0000000000000000 0000000000000000 c000000000000000   # actual_q""")
    assert recipe.pack(values) == golden
    [raw] = rp.split_messages(bytearray(golden))
    assert raw.kind == MT.DATA_PACKAGE
    assert recipe.unpack(raw.payload) == values


def test_decoders_read_the_golden_replies():
    assert rp.decode_urcontrol_version(GOLDEN[3][2][3:]) == (5, 15, 0, 7)
    assert rp.decode_setup_reply(GOLDEN[5][2][3:]) == (1, ("DOUBLE", "NOT_FOUND"))
    assert rp.decode_setup_outputs_request(GOLDEN[4][2][3:]) == (500.0, ("timestamp", "actual_q"))
    assert rp.decode_text_message(GOLDEN[12][2][3:]) == rp.TextMessage("hi", "Controller", rp.MessageLevel.ERROR)
    assert rp.decode_protocol_version_request(GOLDEN[0][2][3:]) == 2


def test_split_keeps_an_incomplete_message_for_later():
    stream = bytearray(rp.start() + rp.pause()[:2])
    assert [m.kind for m in rp.split_messages(stream)] == [MT.CONTROL_PACKAGE_START]
    stream += rp.pause()[2:]
    assert [m.kind for m in rp.split_messages(stream)] == [MT.CONTROL_PACKAGE_PAUSE]
    assert stream == bytearray()


def test_a_size_smaller_than_the_header_is_corrupt():
    with pytest.raises(RobotError, match="smaller than its header"):
        rp.split_messages(bytearray(b"\x00\x01\x55"))


def test_data_package_of_the_wrong_length_is_refused():
    recipe = rp.Recipe(1, ("timestamp",), ("DOUBLE",))
    with pytest.raises(RobotError, match="expected 9"):
        recipe.unpack(b"\x01\x00")


def test_malformed_text_message_is_an_error():
    with pytest.raises(RobotError, match="malformed RTDE text message"):
        rp.decode_text_message(b"\x05hi")


def test_recipe_with_unknown_type_is_refused():
    with pytest.raises(RobotError, match="actual_q \\(NOT_FOUND\\)"):
        rp.Recipe(1, ("actual_q",), ("NOT_FOUND",))
