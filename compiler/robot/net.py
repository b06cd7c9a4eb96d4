"""Socket helpers: every connection has a timeout and fails with a RobotError naming what it tried."""
from __future__ import annotations

import ipaddress
import socket

from compiler.errors import RobotError

DEFAULT_TIMEOUT_S = 5.0


class ConnectionLost(RobotError):
    """The controller closed the connection or stopped sending."""


def open_connection(host: str, port: int, what: str, timeout_s: float = DEFAULT_TIMEOUT_S) -> socket.socket:
    """A connected TCP socket with `timeout_s` on every operation; `what` names the service in errors."""
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as exc:
        raise RobotError(f"cannot connect to the {what} at {host}:{port}: {exc.strerror or exc}") from None
    sock.settimeout(timeout_s)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


def is_loopback(host: str) -> bool:
    """True when `host` resolves to a loopback address only (no confirmation needed there)."""
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(info[4][0]).is_loopback for info in infos)
