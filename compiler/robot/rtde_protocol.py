"""RTDE protocol v2 wire format: message framing, payload codecs, field types.

Pure functions on bytes, shared by our client and the emulator. Every message
is `uint16 size` (including the 3-byte header) + `uint8 type` + payload, all
big-endian (UniversalRobots' RTDE_Python_Client_Library, `serialize.py`).
"""
from __future__ import annotations

import enum
import struct
from dataclasses import dataclass, field

from compiler.errors import RobotError

PROTOCOL_VERSION = 2
HEADER = struct.Struct(">HB")
MAX_MESSAGE_BYTES = 0xFFFF


class MessageType(enum.IntEnum):
    REQUEST_PROTOCOL_VERSION = ord("V")
    GET_URCONTROL_VERSION = ord("v")
    TEXT_MESSAGE = ord("M")
    DATA_PACKAGE = ord("U")
    CONTROL_PACKAGE_SETUP_OUTPUTS = ord("O")
    CONTROL_PACKAGE_SETUP_INPUTS = ord("I")
    CONTROL_PACKAGE_START = ord("S")
    CONTROL_PACKAGE_PAUSE = ord("P")


class MessageLevel(enum.IntEnum):
    EXCEPTION = 0
    ERROR = 1
    WARNING = 2
    INFO = 3


# RTDE type name -> struct format of one value.
TYPE_FORMATS: dict[str, str] = {
    "DOUBLE": "d",
    "INT32": "i",
    "UINT32": "I",
    "UINT64": "Q",
    "UINT8": "B",
    "BOOL": "?",
    "VECTOR6D": "6d",
    "VECTOR3D": "3d",
    "VECTOR6INT32": "6i",
    "VECTOR6UINT32": "6I",
}
NOT_FOUND = "NOT_FOUND"
IN_USE = "IN_USE"
_VECTOR_WIDTH = {"VECTOR6D": 6, "VECTOR3D": 3, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}


def frame(kind: MessageType, payload: bytes = b"") -> bytes:
    """One complete message: header + payload."""
    size = HEADER.size + len(payload)
    if size > MAX_MESSAGE_BYTES:
        raise RobotError(f"RTDE message {kind.name} too large ({size} bytes > {MAX_MESSAGE_BYTES})")
    return HEADER.pack(size, kind) + payload


@dataclass(frozen=True, slots=True)
class RawMessage:
    kind: int
    payload: bytes


def split_messages(buffer: bytearray) -> list[RawMessage]:
    """Remove every complete message from the front of `buffer` and return them in order."""
    out: list[RawMessage] = []
    offset = 0
    while len(buffer) - offset >= HEADER.size:
        size, kind = HEADER.unpack_from(buffer, offset)
        if size < HEADER.size:
            raise RobotError(f"corrupt RTDE stream: message size {size} is smaller than its header")
        if len(buffer) - offset < size:
            break
        out.append(RawMessage(kind, bytes(buffer[offset + HEADER.size : offset + size])))
        offset += size
    del buffer[:offset]
    return out


# --- requests (client -> controller) -----------------------------------------

def request_protocol_version(version: int = PROTOCOL_VERSION) -> bytes:
    return frame(MessageType.REQUEST_PROTOCOL_VERSION, struct.pack(">H", version))


def get_urcontrol_version() -> bytes:
    return frame(MessageType.GET_URCONTROL_VERSION)


def setup_outputs(frequency_hz: float, names: tuple[str, ...]) -> bytes:
    return frame(MessageType.CONTROL_PACKAGE_SETUP_OUTPUTS, struct.pack(">d", frequency_hz) + ",".join(names).encode("ascii"))


def setup_inputs(names: tuple[str, ...]) -> bytes:
    return frame(MessageType.CONTROL_PACKAGE_SETUP_INPUTS, ",".join(names).encode("ascii"))


def start() -> bytes:
    return frame(MessageType.CONTROL_PACKAGE_START)


def pause() -> bytes:
    return frame(MessageType.CONTROL_PACKAGE_PAUSE)


def decode_setup_outputs_request(payload: bytes) -> tuple[float, tuple[str, ...]]:
    if len(payload) < 8:
        raise RobotError("SETUP_OUTPUTS request shorter than its frequency field")
    (frequency_hz,) = struct.unpack_from(">d", payload)
    return frequency_hz, _names(payload[8:])


def decode_setup_inputs_request(payload: bytes) -> tuple[str, ...]:
    return _names(payload)


def decode_protocol_version_request(payload: bytes) -> int:
    if len(payload) != 2:
        raise RobotError(f"REQUEST_PROTOCOL_VERSION payload must be 2 bytes, got {len(payload)}")
    return struct.unpack(">H", payload)[0]


def _names(raw: bytes) -> tuple[str, ...]:
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise RobotError("RTDE variable names must be ASCII") from None
    return tuple(n.strip() for n in text.split(",")) if text else ()


# --- replies (controller -> client) -------------------------------------------

def protocol_version_reply(accepted: bool) -> bytes:
    return frame(MessageType.REQUEST_PROTOCOL_VERSION, struct.pack(">B", accepted))


def urcontrol_version_reply(version: tuple[int, int, int, int]) -> bytes:
    return frame(MessageType.GET_URCONTROL_VERSION, struct.pack(">IIII", *version))


def setup_reply(kind: MessageType, recipe_id: int, types: tuple[str, ...]) -> bytes:
    return frame(kind, struct.pack(">B", recipe_id) + ",".join(types).encode("ascii"))


def success_reply(kind: MessageType, success: bool) -> bytes:
    return frame(kind, struct.pack(">B", success))


def text_message(message: str, source: str, level: MessageLevel) -> bytes:
    msg = message.encode("ascii", "replace")[:255]
    src = source.encode("ascii", "replace")[:255]
    return frame(MessageType.TEXT_MESSAGE, bytes([len(msg)]) + msg + bytes([len(src)]) + src + bytes([level]))


def decode_bool(payload: bytes, what: str) -> bool:
    if len(payload) != 1:
        raise RobotError(f"{what} reply must be 1 byte, got {len(payload)}")
    return payload[0] != 0


def decode_urcontrol_version(payload: bytes) -> tuple[int, int, int, int]:
    if len(payload) != 16:
        raise RobotError(f"GET_URCONTROL_VERSION reply must be 16 bytes, got {len(payload)}")
    return struct.unpack(">IIII", payload)


def decode_setup_reply(payload: bytes) -> tuple[int, tuple[str, ...]]:
    if not payload:
        raise RobotError("empty recipe setup reply")
    return payload[0], _names(payload[1:])


@dataclass(frozen=True, slots=True)
class TextMessage:
    message: str
    source: str
    level: MessageLevel


def decode_text_message(payload: bytes) -> TextMessage:
    try:
        n = payload[0]
        msg = payload[1 : 1 + n]
        m = payload[1 + n]
        src = payload[2 + n : 2 + n + m]
        level = MessageLevel(payload[2 + n + m])
    except (IndexError, ValueError):
        raise RobotError("malformed RTDE text message") from None
    return TextMessage(msg.decode("ascii", "replace"), src.decode("ascii", "replace"), level)


# --- recipes and data packages ------------------------------------------------

@dataclass(frozen=True, slots=True)
class Recipe:
    """A negotiated recipe: the id, and each field's name and RTDE type, in order."""

    recipe_id: int
    names: tuple[str, ...]
    types: tuple[str, ...]
    codec: struct.Struct = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.names) != len(self.types):
            raise RobotError(f"recipe has {len(self.names)} names but {len(self.types)} types")
        bad = [f"{n} ({t})" for n, t in zip(self.names, self.types) if t not in TYPE_FORMATS]
        if bad:
            raise RobotError(f"recipe fields without a known type: {', '.join(bad)}")
        # Built once: packing/unpacking runs for every package at up to 500 Hz.
        object.__setattr__(self, "codec", struct.Struct(">B" + "".join(TYPE_FORMATS[t] for t in self.types)))

    def pack(self, values: dict[str, object]) -> bytes:
        """A DATA_PACKAGE carrying `values` (vectors as sequences) in recipe order."""
        flat: list[object] = [self.recipe_id]
        for name, kind in zip(self.names, self.types):
            v = values[name]
            if kind in _VECTOR_WIDTH:
                flat.extend(v)  # type: ignore[arg-type]
            else:
                flat.append(v)
        return frame(MessageType.DATA_PACKAGE, self.codec.pack(*flat))

    def unpack(self, payload: bytes) -> dict[str, object]:
        """Values by name; vectors as tuples."""
        s = self.codec
        if len(payload) != s.size:
            raise RobotError(f"data package for recipe {self.recipe_id} has {len(payload)} bytes, expected {s.size}")
        flat = s.unpack(payload)
        if flat[0] != self.recipe_id:
            raise RobotError(f"data package for recipe {flat[0]}, expected {self.recipe_id}")
        out: dict[str, object] = {}
        i = 1
        for name, kind in zip(self.names, self.types):
            w = _VECTOR_WIDTH.get(kind)
            if w is None:
                out[name] = flat[i]
                i += 1
            else:
                out[name] = tuple(flat[i : i + w])
                i += w
        return out
