"""The `cellocc verify` and `cellocc rig check` subcommands (registered by compiler.cli).

Exit statuses: 0 every check holds, 1 a check fails (one line per failure on
stdout), 2 bad input (raised as CelloccError; the CLI prints it), 3 an
internal failure of verify (the CLI catches it: one line, no traceback).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from compiler.errors import CelloccError, RigError
from compiler.fsutil import read_script, write_atomic
from compiler.resources import default_target

EXIT_OK, EXIT_FAILED = 0, 1
VIDEO_FPS = 25.0  # PAL's rate: smooth enough for a bow, and rendered faster than real time at 640x480
VERIFY_EPILOG = """exit status:
  0  every check holds
  1  a check fails (one line per failure on stdout)
  2  bad input: not a cellocc script, a parse error (FILE:line L col C), another rig's script, a bad rig
  3  an internal failure of verify (e.g. out of memory): a bug to report; CELLOCC_DEBUG=1 shows the traceback

videos: .mp4 (H.264, small: recommended) or .gif (about 20 times larger)
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    pv = subparsers.add_parser("verify", help="replay a script and check strings, timing and collisions",
                               epilog=VERIFY_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    pv.add_argument("script", nargs="?", help="the cellocc URScript program to check")
    pv.add_argument("--target", metavar="PATH", help="rig file (default: the shipped reference UR5e rig)")
    pv.add_argument("--report", metavar="PATH", help="write the measurements as JSON")
    pv.add_argument("--plot", metavar="PATH.png", help="plot bow position and hair-string distances")
    pv.add_argument("--video", metavar="PATH.mp4|.gif", help="render the replay offscreen, 640x480 (MP4 recommended)")
    pv.add_argument("--video-fps", type=float, default=VIDEO_FPS, metavar="FPS",
                    help=f"video frame rate (default {VIDEO_FPS:g})")
    pv.add_argument("--explain-rig", action="store_true", help="print the rig fit (as `cellocc rig check`)")
    pv.add_argument("--cello-offset-mm", nargs=3, metavar=("DX", "DY", "DZ"),
                    help="replay against the cello moved this far [mm] in the robot's base frame")
    pv.add_argument("--margin", action="store_true",
                    help="also find how far [mm] the cello may move toward and away from the bow with every note "
                    "still sounding and nothing colliding (calibration_margin_mm in the report)")
    pv.add_argument("-q", "--quiet", action="store_true", help="print only failures")
    pv.set_defaults(run=run_verify)
    pr = subparsers.add_parser("rig", help="rig file tools")
    rsub = pr.add_subparsers(dest="rig_command", metavar="RIG_COMMAND")
    pc = rsub.add_parser("check", help="print the cello geometry fit: residuals, bow axis, string spacing")
    pc.add_argument("--target", metavar="PATH", help="rig file (default: the shipped reference UR5e rig)")
    pc.add_argument("--write", action="store_true", help="(re)fit and store the `cello:` section in the rig file")
    pc.add_argument("--write-to", metavar="PATH", help="(re)fit and write the rig with the new `cello:` section to PATH "
                    "(the rig file is left as it is); the check then measures PATH")
    pc.add_argument("--reference", metavar="DIR", help="folder of the real robot's *-ur5e-rtde.csv logs "
                    "(default: ../shared/reference beside the project, when present)")
    pc.add_argument("--no-logs", action="store_true", help="fit and check against the taught strokes only")
    pc.add_argument("--report", metavar="PATH", help="write spacing, arc radius and residuals as JSON")
    pc.set_defaults(run=run_rig_check)
    pf = rsub.add_parser("fit-motion", help="fit the controller model (speedj dead time) to a run logged by "
                         "`cellocc upload --log`")
    pf.add_argument("log", help="the run log (CSV with target_q_0..5, actual_q_0..5, target_qd_0..5, actual_qd_0..5)")
    pf.add_argument("--target", metavar="PATH", help="the rig to refit (default: the shipped reference UR5e rig)")
    pf.add_argument("-o", "--output", metavar="PATH", help="write the rig with the fitted `controller:` section here "
                    "(may be the --target file itself)")
    pf.add_argument("--report", metavar="PATH", help="write the fit as JSON")
    pf.set_defaults(run=run_rig_fit_motion)
    pr.set_defaults(run=lambda args: _rig_usage(pr))


def _rig_usage(parser: argparse.ArgumentParser) -> int:
    parser.print_help(sys.stderr)
    return 2


def _target(args) -> Path:
    return Path(args.target) if args.target else default_target()


def _sound_summary(r: dict) -> str:
    """The report's sound figures in one line."""
    if r["min_sounding_fraction"] is None:
        return "no notes"
    force = "-" if r["min_force_n"] is None else f"{r['min_force_n']:.2f}-{r['max_force_n']:.2f} N"
    onset = r["max_physical_onset_error_s"]
    return (f"each note sounds at least {r['min_sounding_fraction']:.0%} of its written length "
            f"(median {r['median_sounding_fraction']:.0%}), force {force} on the notes' strings, "
            f"physical onsets {'-' if onset is None else f'within {onset * 1000:.0f} ms'} of the plan")


def cello_offset_m(values: list[str] | None) -> tuple[float, float, float]:
    """--cello-offset-mm DX DY DZ [mm] -> metres; CelloccError unless three finite numbers."""
    if values is None:
        return (0.0, 0.0, 0.0)
    try:
        mm = [float(v) for v in values]
    except ValueError:
        mm = []
    if len(mm) != 3 or not all(math.isfinite(v) for v in mm):
        shown = " ".join(repr(v) if len(v) <= 20 else repr(v[:20]) + "..." for v in values)
        raise CelloccError(f"--cello-offset-mm needs three finite numbers DX DY DZ in mm, got {shown}")
    return (mm[0] / 1000.0, mm[1] / 1000.0, mm[2] / 1000.0)


def run_rig_check(args) -> int:
    from compiler.rig import load_rig
    from compiler.sim.rigcheck import check_rig, format_rig_check
    from compiler.sim.rigfit import DEFAULT_REFERENCE, fit_rig, write_cello_section

    path = _target(args)
    rig = load_rig(path)
    if getattr(args, "no_logs", False):
        reference = None
    else:
        reference = Path(args.reference) if getattr(args, "reference", None) else DEFAULT_REFERENCE
        if getattr(args, "reference", None) and not reference.is_dir():
            raise CelloccError(f"--reference {reference}: no such folder")
    out = Path(args.write_to) if getattr(args, "write_to", None) else (path if args.write else None)
    if out is not None:
        raw = {k: v for k, v in rig.raw.items() if k != "cello"}
        try:
            fit = fit_rig(raw, reference)
        except RigError as exc:  # the fit names the key; the rig file is the path
            raise RigError(exc.message, path=str(path)) from None
        write_cello_section(out, raw, fit, source=path)
        what = f"{len(fit.observations.log_names)} real logs" if fit.observations.log_names else \
            "the taught strokes and priors only (no real logs found)"
        print(f"cellocc: fitted to {what} in {fit.fit_time_s:.1f} s; wrote the cello: section of {out}", file=sys.stderr)
        path = out
        rig = load_rig(path)
    check = check_rig(rig.raw, reference)
    sys.stdout.write(format_rig_check(check, f"{path} ({rig.name})"))
    if getattr(args, "report", None):
        write_atomic(args.report, json.dumps(check.report(), indent=2) + "\n")
    return EXIT_OK if check.ok else EXIT_FAILED


def run_rig_fit_motion(args) -> int:
    from compiler.fsutil import check_writable
    from compiler.rig import load_rig
    from compiler.sim.motion_fit import fit_motion, read_motion_log, write_controller_section

    path = _target(args)
    rig = load_rig(path)
    for out in (args.output, args.report):  # before the fit, so a typo costs nothing
        if out:
            check_writable(out)
    fit = fit_motion(read_motion_log(args.log), rig.limits.control_period_s)
    for line in fit.lines():
        print(line)
    if args.output:
        write_controller_section(args.output, path, fit)
        print(f"cellocc: wrote {args.output}: controller.speedj_dead_time_ticks = {fit.dead_time_ticks}",
              file=sys.stderr)
    if args.report:
        write_atomic(args.report, json.dumps(fit.report(), indent=2) + "\n")
    return EXIT_OK


def run_verify(args) -> int:
    from compiler.rig import load_rig
    from compiler.sim.verify import Verifier

    status = EXIT_OK
    offset_m = cello_offset_m(args.cello_offset_mm)  # bad input before anything is printed
    if args.explain_rig:
        status = run_rig_check(argparse.Namespace(target=args.target, write=False))
        if args.script is None:
            return status
    if args.script is None:
        raise CelloccError("verify needs a script (or --explain-rig alone)")
    text = read_script(args.script)
    if args.video:
        from compiler.sim.render import check_video_path

        check_video_path(args.video)
    rig = load_rig(_target(args))
    verifier = Verifier(rig.raw, rig.path, offset_m)
    verifier.header(text, args.script)  # bad input before anything is opened
    sinks = []
    if args.plot:
        from compiler.sim.render import PlotSeries

        sinks.append(PlotSeries(verifier.geometry))
    video = None
    if args.video:
        from compiler.sim.render import VideoWriter

        video = VideoWriter(verifier.mj_model, args.video, fps=args.video_fps,
                            progress=False if args.quiet else None)
        sinks.append(video)
    margin = None
    try:
        if args.margin:
            result, margin = verifier.calibration_margin(text, args.script, sinks)
        else:
            result = verifier.verify(text, args.script, sinks)
    except BaseException:
        if video is not None:
            video.abort()
        raise
    if video is not None:
        video.close()
    name = Path(args.script).name
    for f in result.failures:
        print(f.line(name))
    counts = result.report["failures"]
    hidden = sum(counts.values()) - len(result.failures)
    if hidden > 0:
        print(f"{name}: ... and {hidden} more failure(s): {', '.join(f'{k} {v}' for k, v in counts.items())}")
    for r in result.report["note_results"]:  # warnings, not failures: the note sounds, with another tone
        sch = r["schelleng"]
        if sch and sch["verdict"] and not args.quiet:
            print(f"{name}: bar {r['bar']} beat {r['beat']:g} (note {r['index']}): warning: {sch['verdict']}: "
                  f"{r['force_n']['median']:.2f} N on {r['strings'][0]} at {r['bow_speed_m_s']['median']:.3f} m/s, "
                  f"{r['sounding_point_m'] * 1000:.0f} mm from the bridge; Schelleng's window "
                  f"{sch['force_min_n']:.2f}-{sch['force_max_n']:.2f} N")
    if args.report:
        write_atomic(args.report, json.dumps(result.report, indent=2) + "\n")
    if args.plot:
        from compiler.sim.render import save_plot

        save_plot(sinks[0], result, args.plot)
    if not args.quiet:
        r = result.report
        lift, clear = r["min_crossing_lift_m"], r["min_clearance_m"]
        late = r["max_score_onset_error_s"]
        behind = f" (planned up to {late * 1000:.0f} ms off the score)" if late > r["max_onset_error_s"] + 0.0005 else ""
        print(f"cellocc: {name}: {'ok' if result.ok else 'FAILED'}: {r['notes']} notes, {r['crossings']} crossings, "
              f"{r['duration_s']:.2f} s, {r['collisions']} collisions, min note contact "
              f"{r['min_note_contact_fraction']:.0%}, min crossing lift "
              f"{'-' if lift is None else f'{lift * 1000:.1f} mm'}, min clearance "
              f"{'-' if clear is None else f'{clear * 1000:.1f} mm'}, max onset error against the plan "
              f"{r['max_onset_error_s'] * 1000:.0f} ms{behind}, {r['realtime_factor']:.0f}x real time", file=sys.stderr)
        print(f"cellocc: {name}: {_sound_summary(r)}", file=sys.stderr)
    if margin is not None:
        for side, m in (("toward the bow", margin.toward), ("away from it", margin.away)):
            then = ("" if m.failed_at_mm is None else
                    f"; at {m.failed_at_mm:.1f} mm: {m.failure.line(name) if m.failure else '?'}")
            print(f"cellocc: {name}: calibration margin {m.margin_mm:.1f} mm {side}"
                  f"{' (or more: the search stops there)' if m.failed_at_mm is None else ''}{then}", file=sys.stderr)
    return status if (result.ok and status == EXIT_OK) else EXIT_FAILED
