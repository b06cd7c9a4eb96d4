"""The `cellocc` command line. The only place that chooses exit statuses.

    cellocc SCORE.mid -o OUT.script       (same as `cellocc compile ...`)
    cellocc check SCORE.mid               (compile, print what needed attention, write nothing)
    cellocc verify | rig | emulate | upload | teach | listen ...
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from compiler import __version__
from compiler.choices import (CHORD_CHOICES, CROSSING_CHOICES, DEFAULT_CROSSINGS, DEFAULT_MOTION, MOTION_CHOICES,
                              PASS_NAMES, PROFILES, TIMING_POLICIES)
from compiler.errors import CelloccError, Level, bounded_line, sanitise_line, summarise_repeats
from compiler.fsutil import check_writable, write_atomic, write_atomic_many

# The compiler (numpy, Pinocchio, jinja2, PyYAML) is imported when a command runs, not to
# print --version or --help; and each subcommand's module imports its own heavy parts.
if TYPE_CHECKING:
    from compiler.driver import CompileOptions

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3
# Commands whose unexpected exceptions (a bug, MemoryError) exit 3 in one line, so that 1 keeps
# meaning "a check failed"; CELLOCC_DEBUG=1 adds the traceback.
INTERNAL_EXIT_COMMANDS = ("verify",)

EXAMPLES = """examples:
  cellocc scores/twinkle.mid -o twinkle.script
  cellocc scores/twinkle.mid -o twinkle.script --report twinkle.json
  cellocc check scores/etude_fast.mid
  cellocc scores/minuet_g.mid -o minuet.script --bowings scores/minuet_g.bowings
  cellocc scores/twinkle_bowed.musicxml -o twinkle_bowed.script
  cellocc scores/etude_fast.mid -o fast.script --tempo-scale 0.22
  cellocc scores/twinkle.mid -o paper.script --profile paper
  cellocc verify twinkle.script --plot twinkle.png
  cellocc emulate --speed 10 &   cellocc upload twinkle.script --host 127.0.0.1 --log run.csv
"""


def _add_compile_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("score", help="MIDI file (type 0 or 1), or MusicXML (.musicxml, .xml, .mxl)")
    p.add_argument("--target", metavar="PATH", help="rig file (default: the shipped reference UR5e rig)")
    p.add_argument("--bowings", metavar="PATH", help="bowings file (see README); always honoured")
    p.add_argument("--report", metavar="PATH", help="write the compile report as JSON")
    p.add_argument("--profile", choices=PROFILES, default="default",
                   help="paper: the paper's rules and lift; default: rig clearances and a minimum bow speed")
    p.add_argument("--track", metavar="N|NAME", help="the track (type 1) or channel (type 0) to play")
    p.add_argument("--part", metavar="N|NAME", help="the MusicXML part to play (default: its only single-staff part)")
    p.add_argument("--chords", choices=CHORD_CHOICES, default="error",
                   help="notes starting together: error (default), or keep the top/bottom voice")
    p.add_argument("--timing", choices=TIMING_POLICIES, default="recover",
                   help="recover: late onsets are caught up within the next notes; strict: refuse")
    p.add_argument("--tempo-scale", type=float, default=1.0, metavar="F",
                   help="play at F times the written tempo (0.8 = 80 %%), steady throughout")
    p.add_argument("--motion", choices=MOTION_CHOICES, default=DEFAULT_MOTION,
                   help=f"legato: one continuous motion per phrase; moves: rest-to-rest moves (default: {DEFAULT_MOTION})")
    p.add_argument("--crossings", choices=CROSSING_CHOICES, default=DEFAULT_CROSSINGS,
                   help="roll: adjacent strings in contact where the motion can (--motion legato); lift: always lift")
    p.add_argument("--dump-ir-after", choices=PASS_NAMES, metavar="PASS",
                   help=f"print the IR after a pass: {', '.join(PASS_NAMES)}")
    p.add_argument("--refuse-large", action="store_true", help="refuse programs too large for the controller")
    p.add_argument("--fail-on-warning", action="store_true", help="exit 1 if any warning was reported")
    p.add_argument("--time-passes", action="store_true", help="print the time each pass took")
    p.add_argument("-q", "--quiet", action="store_true", help="print only warnings and errors")


def _options(args) -> CompileOptions:
    from compiler.driver import CompileOptions

    return CompileOptions(target=args.target, bowings=args.bowings, profile=args.profile, track=args.track,
                          part=args.part, chords=args.chords, timing=args.timing, tempo_scale=args.tempo_scale,
                          dump_ir_after=args.dump_ir_after, refuse_large=args.refuse_large, motion=args.motion,
                          crossings=args.crossings)


def _print_diagnostics(result, args) -> int:
    path = Path(args.score).name
    warnings = sum(d.level is not Level.INFO for d in result.diagnostics)
    for d in summarise_repeats([d for d in result.diagnostics if not (d.level is Level.INFO and args.quiet)]):
        print(d.one_line(path), file=sys.stderr)
    if args.time_passes:
        for name, secs in result.pass_seconds.items():
            print(f"pass {name}: {secs * 1000:.1f} ms", file=sys.stderr)
    return warnings


def run_compile(args) -> int:
    if not args.output:
        raise CelloccError("no output file: give -o OUT.script (or use `cellocc check` to compile without one)")
    for out in (args.output, args.report):  # before the compile, so a typo costs nothing
        if out:
            check_writable(out)
    from compiler.driver import compile_score

    result = compile_score(args.score, _options(args), on_dump=lambda name, text: sys.stdout.write(text))
    warnings = _print_diagnostics(result, args)
    outputs = [(args.output, result.script)]
    if args.report:
        outputs.append((args.report, json.dumps(result.report, indent=2) + "\n"))
    write_atomic_many(outputs)
    if not args.quiet:
        r = result.report
        print(f"cellocc: wrote {args.output}: {r['notes']} notes, {r['crossings']} crossings, "
              f"{r['performance_duration_s']:.2f} s (score {r['score']['duration_s']:.2f} s), "
              f"max onset error {r['max_onset_error_s'] * 1000:.1f} ms", file=sys.stderr)
    return EXIT_FAILED if (args.fail_on_warning and warnings) else EXIT_OK


def run_check(args) -> int:
    from compiler.driver import compile_score

    result = compile_score(args.score, _options(args), on_dump=lambda name, text: sys.stdout.write(text))
    warnings = _print_diagnostics(result, argparse.Namespace(**{**vars(args), "quiet": True}))
    if args.report:
        write_atomic(args.report, json.dumps(result.report, indent=2) + "\n")
    sys.stdout.write(check_table(result))
    return EXIT_FAILED if (args.fail_on_warning and warnings) else EXIT_OK


def check_table(result) -> str:
    """A table a musician can read: notes that needed attention, then totals."""
    rows = [("bar:beat", "note", "string", "what happened")]
    for d in result.diagnostics:
        w = d.where
        if w.note is None and w.bar is None:
            continue
        place = f"{w.bar}:{w.beat:g}" if w.bar is not None else "-"
        rows.append((place, "-" if w.note is None else str(w.note), _string_of(result, w.note), d.message))
    r = result.report
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    lines = [f"{a:<{widths[0]}}  {b:>{widths[1]}}  {c:<{widths[2]}}  {d}" for a, b, c, d in rows]
    lines.append("")
    lines.append(f"notes {r['notes']}, fingered {r['fingered_notes']}, crossings {r['crossings']}, "
                 f"retakes {r['retakes']}, rests {r['rests']}, bows {r['bows']}")
    lines.append(f"shortened {r['shortened_notes']}, late {r['late_notes']}, max onset error "
                 f"{r['max_onset_error_s'] * 1000:.1f} ms, tempo scale that holds every onset: "
                 f"{'none found' if r['max_tempo_scale'] is None else format(r['max_tempo_scale'], 'g')}")
    lines.append(f"planned {r['performance_duration_s']:.2f} s for a {r['score']['duration_s']:.2f} s score; "
                 f"timing policy {r['timing_policy']}")
    return "\n".join(lines) + "\n"


def _string_of(result, note) -> str:
    import re

    if note is None:
        return "-"
    m = re.search(rf"^\s*# note: {note} \S+ \S+ (\S+) ", result.script, re.M)
    return m.group(1) if m else "-"


SUBCOMMANDS = ("compile", "check", "verify", "rig", "emulate", "upload", "teach", "listen", "batch")


class _Parser(argparse.ArgumentParser):
    """argparse with a usage error as the house's one line (subcommand parsers are of this class too)."""

    def error(self, message: str):
        sub = self.prog.removeprefix("cellocc").strip()
        line = bounded_line(f"{sub + ': ' if sub else ''}{message} (see `{self.prog} --help`)")
        self.exit(EXIT_BAD_INPUT, f"cellocc: error: {line}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="cellocc", description="Compile a MIDI score into a URScript program that bows a cello with a UR5e.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"cellocc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    pc = sub.add_parser("compile", help="compile a score (the default command)", epilog=EXAMPLES,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_compile_options(pc)
    pc.add_argument("-o", "--output", metavar="OUT.script", help="the URScript program to write")
    pc.set_defaults(run=run_compile)
    pk = sub.add_parser("check", help="compile without writing a script; print what needed attention")
    _add_compile_options(pk)
    pk.set_defaults(run=run_check)
    for module in ("compiler.sim.commands", "compiler.robot.commands", "compiler.listen.commands",
                   "compiler.batch.commands"):
        try:
            mod = __import__(module, fromlist=["register"])
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            continue
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] not in SUBCOMMANDS and not argv[0].startswith("-"):
        argv.insert(0, "compile")  # `cellocc SCORE.mid ...`
    elif argv and argv[0].startswith("-") and argv[0] not in ("-h", "--help", "--version"):
        argv.insert(0, "compile")
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return args.run(args)
    except CelloccError as exc:
        print(f"cellocc: error: {exc.one_line()}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("cellocc: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `cellocc ... | head`: the reader left; not an error of ours
        sys.stderr.close()
        return EXIT_OK
    except Exception as exc:  # MemoryError included
        if args.command not in INTERNAL_EXIT_COMMANDS:
            raise
        if os.environ.get("CELLOCC_DEBUG") == "1":
            import traceback

            traceback.print_exc()
        text = sanitise_line(exc)
        print(f"cellocc: internal error: {args.command}: {type(exc).__name__}{': ' + text if text else ''} "
              f"(a bug in cellocc, please report it; CELLOCC_DEBUG=1 prints the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
