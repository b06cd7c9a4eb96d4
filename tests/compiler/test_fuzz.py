"""Fuzz: seeded mutants of the shipped scores and bowings never give a traceback, a hang or more than one line.

A seeded mutator (byte flips, truncations, corrupted chunk lengths, inserted meta events,
huge variable-length numbers) makes MUTANTS mutants of scores/*.mid and BOWINGS_MUTANTS of
scores/minuet_g.bowings. Every one is read through the compiler's input boundary (the
driver's frontend: read_midi with the rig's score_limits, the IR check, strings and
bowings) and, when refused, formatted as the CLI prints a CelloccError. A seeded sample also
runs end to end through compiler.cli.main (a compile is ~0.5 s, too slow for every mutant).
Each mutant runs under a watchdog: one taking over HANG_S is a hang (a hang detector, not a
timing assertion).
"""
from __future__ import annotations

import contextlib
import io
import random
import signal
import traceback
from collections import Counter
from pathlib import Path

import pytest

from compiler.cli import main
from compiler.errors import CelloccError
from compiler.frontend.bowings import parse_bowings
from compiler.frontend.midi import read_midi
from compiler.passes.bowing import AssignBowing
from compiler.passes.strings import AssignStrings
from compiler.resources import default_target
from compiler.rig import load_rig
from compiler.passes.base import PassContext, run_pass
from tests.compiler.conftest import vlq

SCORES = Path(__file__).resolve().parents[2] / "scores"
SEED = 20261217
MUTANTS = 360
BOWINGS_MUTANTS = 120
CLI_REFUSED = 24  # refused mutants also run through compiler.cli.main
CLI_ACCEPTED = 6  # accepted mutants compiled end to end through compiler.cli.main
HANG_S = 20
# Scores that compile in about half a second, for the end-to-end sample.
QUICK = ("twinkle.mid", "lightly_row.mid", "minuet_g.mid")


class Hang(BaseException):
    """Raised by the watchdog; a BaseException so that no `except Exception` in cellocc swallows it."""


@contextlib.contextmanager
def watchdog(seconds: int):
    def fire(signum, frame):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


# --- the mutator -------------------------------------------------------------------------------

def chunks(data: bytes) -> list[tuple[int, int]]:
    """(offset of the chunk header, declared length) of each chunk of a well-formed file."""
    out, pos = [], 0
    while pos + 8 <= len(data):
        length = int.from_bytes(data[pos + 4:pos + 8], "big")
        out.append((pos, length))
        pos += 8 + length
    return out


def insert_in_track(data: bytearray, rng: random.Random, event: bytes) -> bytearray:
    """`event` at the start of a track or before its end-of-track, the chunk length kept right."""
    tracks = [(p, n) for p, n in chunks(bytes(data)) if data[p:p + 4] == b"MTrk"]
    if not tracks:
        return data
    pos, length = rng.choice(tracks)
    at = pos + 8 if rng.random() < 0.5 or length < 4 else pos + 8 + length - 4
    data[at:at] = event
    data[pos + 4:pos + 8] = ((length + len(event)) % (1 << 32)).to_bytes(4, "big")
    return data


def random_meta(rng: random.Random) -> bytes:
    kind = rng.choice([0x51, 0x58, 0x59, 0x2F, 0x03, 0x01, 0x7F, 0x20, 0x54, rng.randrange(256)])
    body = bytes(rng.randrange(256) for _ in range(rng.choice([0, 1, 2, 3, 4, 5, rng.randrange(300)])))
    if kind == 0x59 and rng.random() < 0.5:
        body = b"\x99\x05"  # the key signature mido cannot decode
    if kind == 0x51 and rng.random() < 0.3:
        body = rng.choice([b"\x00\x00\x00", b"\xff\xff\xff", b"\x00\x00\x01"])
    length = len(body) if rng.random() < 0.8 else rng.randrange(1 << 21)  # sometimes a lie
    return vlq(rng.choice([0, rng.randrange(1 << 28)])) + bytes([0xFF, kind]) + vlq(length) + body


def mutate(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    out = bytearray(data)
    ops = []
    for _ in range(rng.choice([1, 1, 2, 3])):
        op = rng.choice(["flip", "flip", "truncate", "chunk_length", "meta", "meta", "huge_vlq", "splice"])
        ops.append(op)
        if op == "flip" and out:
            for _ in range(rng.randrange(1, 6)):
                i = rng.randrange(len(out))
                out[i] ^= rng.randrange(1, 256)
        elif op == "truncate" and out:
            del out[rng.randrange(len(out)):]
        elif op == "chunk_length":
            found = chunks(bytes(out))
            if found:
                pos, length = rng.choice(found)
                new = rng.choice([0, 1, length - 1, length + 1, length * 2, 0xFFFFFFFF, rng.randrange(1 << 32)])
                out[pos + 4:pos + 8] = (new % (1 << 32)).to_bytes(4, "big")
        elif op == "meta":
            out = insert_in_track(out, rng, random_meta(rng))
        elif op == "huge_vlq":
            delta = rng.choice([b"\xff\xff\xff\x7f", b"\x8f\xff\xff\xff\x7f", b"\xff" * rng.randrange(5, 40) + b"\x00"])
            event = rng.choice([b"\xff\x01\x00", bytes([0x90, rng.randrange(36, 84), 80]),
                                bytes([0x80, rng.randrange(36, 84), 0]), b"\xff\x2f\x00"])
            out = insert_in_track(out, rng, delta + event)
        elif op == "splice" and len(out) > 20:
            a, b = sorted(rng.randrange(14, len(out)) for _ in range(2))
            out[a:a] = out[a:b] * rng.randrange(1, 4)
    return bytes(out), "+".join(ops)


def mutate_bowings(text: str, rng: random.Random) -> str:
    lines = text.splitlines()
    for _ in range(rng.randrange(1, 4)):
        op = rng.choice(["digits", "duplicate", "token", "bytes", "truncate", "sequential", "bar"])
        i = rng.randrange(len(lines))
        if op == "digits":
            lines[i] = f"{'9' * rng.choice([7, 400, 5000])}:{'1' * rng.choice([1, 5000])} down"
        elif op == "duplicate":
            lines.insert(i, lines[i].replace("down", rng.choice(["up", "down"])))
        elif op == "token":
            lines[i] += " " + rng.choice(["x" * 10_000, "sul-tasto", "|", "d u", "1:1", ":", "0:0 up", "1:1e9 up"])
        elif op == "bytes":
            lines[i] = "".join(chr(rng.randrange(0, 0x110000)) if rng.random() < 0.3 else c for c in lines[i])
        elif op == "truncate":
            lines = lines[:i]
        elif op == "sequential":
            lines[i] = " ".join(rng.choice(["d", "u", "-", "|"]) for _ in range(rng.randrange(1, 50)))
        elif op == "bar":
            lines[i] = f"{rng.randrange(0, 100)}:{rng.choice(['1', '2.5', '0', '7.333'])} {rng.choice(['down', 'up'])}"
        if not lines:
            lines = [""]
    return "\n".join(lines) + "\n"


# --- running a mutant --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def shipped_rig():
    return load_rig(default_target())


def frontend(path: Path, rig, bowings_text: str | None = None) -> tuple[int, str]:
    """The compile's input boundary as the driver runs it; (exit status the CLI gives, its stderr)."""
    try:
        score, diags = read_midi(path, limits=rig.score_limits)
        score.verify()
        perf = run_pass(AssignStrings(), score, PassContext(rig, "default"), diags, verify=False)
        bowings = parse_bowings(bowings_text, str(path.with_suffix(".bowings"))) if bowings_text else None
        run_pass(AssignBowing(bowings), perf, PassContext(rig), diags, verify=False)
    except CelloccError as exc:
        return 2, f"cellocc: error: {exc.one_line()}\n"  # as compiler.cli.main prints it
    return 0, ""


def cli(*argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse
            rc = exc.code
    return rc, err.getvalue()


def check_outcome(name: str, rc: int, err: str, problems: list[str]) -> None:
    errors = [ln for ln in err.splitlines() if ln.startswith("cellocc: error: ")]
    if rc not in (0, 1, 2):
        problems.append(f"{name}: exit {rc}")
    if "Traceback" in err:
        problems.append(f"{name}: traceback")
    if len(errors) > 1:
        problems.append(f"{name}: {len(errors)} error lines")
    if rc == 2 and len(errors) != 1:
        problems.append(f"{name}: exit 2 without its one error line: {err[:300]!r}")
    if any(ord(c) < 32 and c != "\n" for c in err):
        problems.append(f"{name}: a control character on stderr")


def run_guarded(name: str, fn, problems: list[str], hangs: list[str]):
    try:
        with watchdog(HANG_S):
            return fn()
    except Hang:
        hangs.append(name)
    except Exception:  # anything but a CelloccError is a bug: the CLI would print a traceback
        problems.append(f"{name}: traceback\n{traceback.format_exc(limit=-6)}")
    return None


def test_fuzz_scores_and_bowings(shipped_rig, tmp_path):
    rng = random.Random(SEED)
    sources = sorted(SCORES.glob("*.mid"))
    assert len(sources) >= 5
    bowings_text = (SCORES / "minuet_g.bowings").read_text()
    problems: list[str] = []
    hangs: list[str] = []
    exits: Counter = Counter()
    refused: list[Path] = []
    accepted: list[Path] = []
    for k in range(MUTANTS):
        src = sources[k % len(sources)]
        data, ops = mutate(src.read_bytes(), rng)
        path = tmp_path / f"m{k:03d}_{src.name}"
        path.write_bytes(data)
        result = run_guarded(f"mutant {k} of {src.name} ({ops})", lambda: frontend(path, shipped_rig), problems, hangs)
        if result is not None:
            exits[result[0]] += 1
            check_outcome(f"mutant {k} of {src.name} ({ops})", *result, problems)
            (refused if result[0] == 2 else accepted).append(path)
    minuet = SCORES / "minuet_g.mid"
    bowings_exits: Counter = Counter()
    for k in range(BOWINGS_MUTANTS):
        text = mutate_bowings(bowings_text, rng)
        result = run_guarded(f"bowings mutant {k}", lambda: frontend(minuet, shipped_rig, text), problems, hangs)
        if result is not None:
            bowings_exits[result[0]] += 1
            check_outcome(f"bowings mutant {k}", *result, problems)
            if k < 8:  # and through the command line, as a file
                bowings = tmp_path / f"b{k:03d}.bowings"
                bowings.write_text(text, errors="surrogatepass")
                if result[0] == 2:
                    rc, err = cli("check", minuet, "--bowings", bowings)
                    check_outcome(f"bowings mutant {k} (cli)", rc, err, problems)
                    if rc != 2:
                        problems.append(f"bowings mutant {k}: the frontend refused it, the CLI exited {rc}")

    # end to end through the command line: a sample of refused mutants, and a few accepted ones
    cli_exits: Counter = Counter()
    for path in rng.sample(refused, min(CLI_REFUSED, len(refused))):
        result = run_guarded(f"{path.name} (cli)", lambda: cli("check", path), problems, hangs)
        if result is not None:
            cli_exits[result[0]] += 1
            check_outcome(f"{path.name} (cli)", *result, problems)
            if result[0] != 2:
                problems.append(f"{path.name}: the frontend refused it, the CLI exited {result[0]}")
    quick = [p for p in accepted if p.name.split("_", 1)[1] in QUICK]
    for path in rng.sample(quick, min(CLI_ACCEPTED, len(quick))):
        out = tmp_path / (path.stem + ".script")
        result = run_guarded(f"{path.name} (cli compile)", lambda: cli(path, "-o", out), problems, hangs)
        if result is not None:
            cli_exits[result[0]] += 1
            check_outcome(f"{path.name} (cli compile)", *result, problems)

    print(f"\nfuzz: {MUTANTS} score mutants, exits {dict(sorted(exits.items()))}; "
          f"{BOWINGS_MUTANTS} bowings mutants, exits {dict(sorted(bowings_exits.items()))}; "
          f"through the CLI: {sum(cli_exits.values())}, exits {dict(sorted(cli_exits.items()))}; "
          f"tracebacks and other problems {len(problems)}, hangs {len(hangs)}")
    assert not hangs, hangs
    assert not problems, "\n".join(problems[:10])
    # the mutator reaches both sides of the boundary, or the test proves little
    assert exits[0] >= MUTANTS // 10 and exits[2] >= MUTANTS // 3, exits
    assert bowings_exits[0] >= 5 and bowings_exits[2] >= BOWINGS_MUTANTS // 3, bowings_exits
