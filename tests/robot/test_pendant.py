"""`upload --to-pendant` against a loopback SFTP server built on paramiko's server API."""
from __future__ import annotations

import os
import socket
import threading
from pathlib import Path

import paramiko
import pytest

from compiler.cli import main

from .handmade import handmade_script

USER, PASSWORD = "ur", "easybot"


class _Auth(paramiko.ServerInterface):
    def check_auth_password(self, username: str, password: str) -> int:
        ok = (username, password) == (USER, PASSWORD)
        return paramiko.AUTH_SUCCESSFUL if ok else paramiko.AUTH_FAILED

    def get_allowed_auths(self, username: str) -> str:
        return "password"

    def check_channel_request(self, kind: str, chanid: int) -> int:
        return paramiko.OPEN_SUCCEEDED if kind == "session" else paramiko.OPEN_FAILED_ADMINISTRATIVELY_PROHIBITED


class _Handle(paramiko.SFTPHandle):
    def stat(self):
        return paramiko.SFTPAttributes.from_stat(os.fstat(self.readfile.fileno()))


class _RootedSftp(paramiko.SFTPServerInterface):
    """Serves the folder `root` (set per server) as `/`."""

    root: Path

    def _real(self, path: str) -> str:
        return str(self.root) + self.canonicalize(path)

    def stat(self, path: str):
        try:
            return paramiko.SFTPAttributes.from_stat(os.stat(self._real(path)))
        except OSError as exc:
            return paramiko.SFTPServer.convert_errno(exc.errno)

    lstat = stat

    def open(self, path: str, flags: int, attr):
        try:
            fd = os.open(self._real(path), flags, 0o644)
        except OSError as exc:
            return paramiko.SFTPServer.convert_errno(exc.errno)
        handle = _Handle(flags)
        handle.readfile = handle.writefile = os.fdopen(fd, "rb+" if flags & (os.O_WRONLY | os.O_RDWR) else "rb")
        return handle


@pytest.fixture
def sftp_server(tmp_path):
    """One-connection-at-a-time SFTP server on 127.0.0.1 serving tmp_path/root; yields (port, root)."""
    root = tmp_path / "root"
    (root / "programs").mkdir(parents=True)
    host_key = paramiko.ECDSAKey.generate()
    sftp_class = type("Sftp", (_RootedSftp,), {"root": root})
    listener = socket.create_server(("127.0.0.1", 0))
    listener.settimeout(0.2)
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                conn, _ = listener.accept()
            except socket.timeout:
                continue
            transport = paramiko.Transport(conn)
            transport.add_server_key(host_key)
            transport.set_subsystem_handler("sftp", paramiko.SFTPServer, sftp_class)
            try:
                transport.start_server(server=_Auth())
                while transport.is_active() and not stop.is_set():
                    stop.wait(0.05)
            except (paramiko.SSHException, EOFError):
                pass
            finally:
                transport.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield listener.getsockname()[1], root
    stop.set()
    thread.join(timeout=10)
    listener.close()


def pendant_args(script: Path, port: int, *extra: str) -> list[str]:
    return ["upload", str(script), "--host", "127.0.0.1", "--to-pendant", "--sftp-port", str(port), *extra]


def test_script_and_readme_are_copied_byte_for_byte(sftp_server, tmp_path, monkeypatch, capsys):
    port, root = sftp_server
    script = tmp_path / "twinkle.script"
    script.write_text(handmade_script([("D", 0.5), ("A", 0.5)]))
    monkeypatch.setenv("CELLOCC_SFTP_USER", USER)
    monkeypatch.setenv("CELLOCC_SFTP_PASSWORD", PASSWORD)
    assert main(pendant_args(script, port)) == 0
    assert "copied /programs/twinkle.script" in capsys.readouterr().out
    assert (root / "programs" / "twinkle.script").read_bytes() == script.read_bytes()
    readme = (root / "programs" / "twinkle.txt").read_text()
    assert readme.startswith("cellocc_handmade: written by cellocc") and "  1 A3 A up" in readme


def test_wrong_password_is_a_clear_error(sftp_server, tmp_path, capsys):
    port, root = sftp_server
    script = tmp_path / "piece.script"
    script.write_text(handmade_script([("D", 0.5)]))
    rc = main(pendant_args(script, port, "--sftp-user", USER, "--sftp-password", "wrong"))
    assert rc == 1
    assert f"SFTP login to 127.0.0.1:{port} as 'ur' refused: wrong user or password" in capsys.readouterr().err
    assert list((root / "programs").iterdir()) == []


def test_missing_folder_is_reported(sftp_server, tmp_path, capsys):
    port, _ = sftp_server
    script = tmp_path / "piece.script"
    script.write_text(handmade_script([("D", 0.5)]))
    rc = main(pendant_args(script, port, "--sftp-user", USER, "--sftp-password", PASSWORD, "--dir", "/nowhere"))
    assert rc == 1 and "SFTP write into /nowhere on 127.0.0.1 failed" in capsys.readouterr().err


def test_no_login_is_bad_input(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("CELLOCC_SFTP_USER", raising=False)
    monkeypatch.delenv("CELLOCC_SFTP_PASSWORD", raising=False)
    script = tmp_path / "piece.script"
    script.write_text(handmade_script([("D", 0.5)]))
    assert main(pendant_args(script, 1)) == 2
    assert "--to-pendant needs a login" in capsys.readouterr().err
