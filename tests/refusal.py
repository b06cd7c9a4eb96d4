"""The one-line refusal every bad input gets (README, Command line), checked the same way by each suite."""
from __future__ import annotations

from compiler.cli import main


def refused(capsys, tmp_path, path, *extra) -> str:
    """Compile path: exit 2, exactly one line `cellocc: error: ...` on stderr, no traceback, no script left."""
    out = tmp_path / "out.script"
    assert main([str(path), "-o", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("cellocc: error: ") and "Traceback" not in err, err
    assert not out.exists()
    return err.strip()
