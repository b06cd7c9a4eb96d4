import pytest

from compiler.sim.urscript import Controller, parse_program
from script_text import body


@pytest.fixture
def run(model, safe_q):
    """Run a program body to its end; returns the finished Controller."""

    def _run(*lines: str, max_time_s: float = 60.0) -> Controller:
        ctl = Controller(parse_program(body(*lines), path="t.script"), model, safe_q)
        ctl.run(max_time_s=max_time_s)
        return ctl

    return _run
