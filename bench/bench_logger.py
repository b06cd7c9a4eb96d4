"""How fast `cellocc upload --log` can log: play a score on `cellocc emulate` at rising speeds.

    .venv/bin/python bench/bench_logger.py [--score scores/twinkle.mid] [--speeds 10 20 40 80]

At speed S the emulator produces S x 500 RTDE packages per wall-clock second;
the logger keeps up while `dropped` stays 0 (the emulator, like the controller,
drops packages for a reader that falls behind by more than its buffer).
Prints one line per speed: rows, wall time, rows per second, dropped packages, max onset error.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from compiler.cli import main as cellocc
from compiler.driver import CompileOptions, compile_score

_LISTENING = re.compile(r"secondary=(\d+) rtde=(\d+) dashboard=(\d+)")
_CLI = "import sys; from compiler.cli import main; sys.exit(main(sys.argv[1:]))"


def run_once(script: Path, speed: float, workdir: Path) -> dict:
    emulator = subprocess.Popen([sys.executable, "-c", _CLI, "emulate", "--secondary-port", "0", "--rtde-port", "0",
                                 "--dashboard-port", "0", "--speed", str(speed)],
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        m = _LISTENING.search(emulator.stdout.readline())  # type: ignore[union-attr]
        if m is None:
            raise SystemExit("the emulator did not start")
        secondary, rtde, dashboard = m.groups()
        log, report = workdir / f"run-{speed:g}.csv", workdir / f"run-{speed:g}.json"
        start = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
                rc = cellocc(["upload", str(script), "--host", "127.0.0.1", "--port", secondary, "--rtde-port", rtde,
                          "--dashboard-port", dashboard, "--log", str(log), "--report", str(report)])
        wall_s = time.perf_counter() - start
        rep = json.loads(report.read_text())
        return {"speed": speed, "rc": rc, "rows": rep["rows"], "wall_s": wall_s, "rows_per_s": rep["rows"] / wall_s,
                "dropped": rep["dropped_packets"], "max_onset_error_s": rep["max_onset_error_s"]}
    finally:
        emulator.terminate()
        emulator.communicate(timeout=10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--score", type=Path, default=Path(__file__).resolve().parents[1] / "scores" / "twinkle.mid")
    parser.add_argument("--speeds", type=float, nargs="+", default=[10.0, 20.0, 40.0, 80.0])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        script = workdir / "piece.script"
        script.write_text(compile_score(args.score, CompileOptions()).script)
        results = [run_once(script, speed, workdir) for speed in args.speeds]
    print(f"{'speed':>6} {'rc':>3} {'rows':>7} {'wall s':>7} {'rows/s':>8} {'dropped':>8} {'max onset err ms':>17}")
    for r in results:
        err = "-" if r["max_onset_error_s"] is None else f"{r['max_onset_error_s'] * 1000:.1f}"
        print(f"{r['speed']:>6g} {r['rc']:>3} {r['rows']:>7} {r['wall_s']:>7.2f} {r['rows_per_s']:>8.0f} "
              f"{r['dropped']:>8} {err:>17}")


if __name__ == "__main__":
    main()
