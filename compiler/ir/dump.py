"""Short, stable text dumps of each IR level (for --dump-ir-after and pass tests)."""
from __future__ import annotations

from compiler.ir.common import note_name
from compiler.ir.motion import Comment, Mark, MotionProgram, Move, Trajectory, Wait
from compiler.ir.performance import Performance, PerfNote, PerfRest, Transition
from compiler.ir.score import Score


def _f(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def dump_score(score: Score) -> str:
    lines = [f"score {score.source_path!s} track={score.track} notes={len(score.notes)} "
             f"duration_s={_f(score.duration_s)} tempo_scale={score.tempo_scale:g}"]
    for n in score.notes:
        lines.append(f"  note {n.index} {n.name} pitch={n.pitch} vel={n.velocity} onset_s={_f(n.onset_s)} "
                     f"duration_s={_f(n.duration_s)} bar={n.bar} beat={n.beat:g}" + _written(n))
    return "\n".join(lines) + "\n"


def _written(n) -> str:
    """What the score wrote beyond pitch and time (MIDI: only the dynamic from the velocity)."""
    out = f" double_stop={note_name(n.double_stop_pitch)}" if n.double_stop_pitch is not None else ""
    out += f" dynamic={n.dynamic.value}" if n.dynamic is not None else ""
    if n.hairpin is not None:
        out += f" {n.hairpin.kind.value}={n.hairpin.start_level:.2f}->{n.hairpin.end_level:.2f}"
    if n.bow is not None:
        out += f" bow={n.bow.value}"
    if n.slur is not None:
        out += f" slur={n.slur}"
    if n.articulations:
        out += f" articulations={','.join(a.value for a in n.articulations)}"
    return out + (" fermata" if n.fermata else "")


def dump_performance(perf: Performance) -> str:
    lines = [f"performance profile={perf.profile} timing={perf.timing_policy} items={len(perf.items)}"]
    why = perf.bow_reasons
    for it in perf.items:
        if isinstance(it, PerfNote):
            n = it.note
            head = (f"  note {n.index} {n.name} on {it.string.value if it.string else '?'}"
                    f"{f' with {note_name(n.double_stop_pitch)} on {it.double_stop.value}' if it.double_stop else ''}"
                    f"{' fingered' if it.fingered else ''} mark={it.bow_mark.value if it.bow_mark else '-'}"
                    f"{' fixed' if it.bow_explicit else ''}{f' why={why[n.index].value}' if why else ''}"
                    f"{f' slur={n.slur}' if n.slur is not None else ''}")
            if it.sounding:
                head += f" sounds {_f(it.sounding.start_s)}..{_f(it.sounding.end_s)}"
            lines.append(head)
            if it.playing is not None:
                p = it.playing
                lines.append(f"    playing level={p.level:.2f} bow_speed_m_s={p.bow_speed_m_s:.4f} "
                             f"force_n={p.force_n:.3f} ({p.force_start_n:.3f}->{p.force_end_n:.3f}"
                             f"{f', attack {p.attack_force_n:.3f} for {p.attack_s:g} s' if p.attack_s else ''}) "
                             f"sounding_point_m={p.sounding_point_m:.4f}"
                             f"{f' sounds {p.sounding_fraction:.0%}' if p.sounding_fraction < 1 else ''}")
            for st in it.strokes:
                lines.append(f"    stroke {st.bow.value} u {st.u_start:.4f}->{st.u_end:.4f} "
                             f"length_m={st.length_m:.4f} share={st.share:.3f} {st.case.value}")
        elif isinstance(it, Transition):
            span = f" {_f(it.span.start_s)}..{_f(it.span.end_s)}" if it.span else ""
            lb = f" lower_bound_s={_f(it.lower_bound_s)}" if it.lower_bound_s is not None else ""
            frm = it.from_string.value + (f"+{it.from_double_stop.value}" if it.from_double_stop else "")
            to = it.to_string.value + (f"+{it.to_double_stop.value}" if it.to_double_stop else "")
            if it.roll is not None:
                r = it.roll
                lb += (f" lead_s={_f(r.lead_s)} trail_s={_f(r.trail_s)} band {r.band_lo:.3f}..{r.band_hi:.3f}"
                       f" rate={r.speed_per_s:.2f}/s")
            if it.path is not None:
                p = it.path
                lb += (f" path {'+'.join(m.label for m in p.moves)} lift_m={p.lift_m:.4f}"
                       f" clearance_m={_f(p.min_clearance_m, 4)} body_clearance_m={_f(p.body_clearance_m, 4)}")
            lines.append(f"  {it.kind.value} {frm}->{to} "
                         f"u {it.u_from:.4f}->{it.u_to:.4f} before note {it.before_note}{span}{lb}")
        elif isinstance(it, PerfRest):
            span = f" planned {_f(it.span.start_s)}..{_f(it.span.end_s)}" if it.span else ""
            lines.append(f"  rest after note {it.after_note} written {_f(it.written.start_s)}.."
                         f"{_f(it.written.end_s)}{' lifted' if it.lifted else ''}{span}")
    return "\n".join(lines) + "\n"


def dump_motion(prog: MotionProgram) -> str:
    p = prog.period_s
    lines = [f"motion {prog.name} ticks={prog.end_tick} period_s={p:g} start_tick={prog.program_start_tick}"]
    for ins in prog.instrs:
        if isinstance(ins, Move):
            lines.append(f"  @{ins.start_tick * p:.3f} {ins.kind.value} t={ins.duration_ticks * p:.3f} "
                         f"a={ins.accel:.4g} v={ins.speed:.4g} {ins.label}")
        elif isinstance(ins, Wait):
            lines.append(f"  @{ins.start_tick * p:.3f} sleep t={ins.duration_ticks * p:.3f} {ins.label}")
        elif isinstance(ins, Mark):
            lines.append(f"  @{ins.tick * p:.3f} mark note={ins.note_index} event={ins.event}")
        elif isinstance(ins, Comment):
            lines.append(f"  # {ins.text}")
        elif isinstance(ins, Trajectory):
            lines.append(f"  @{ins.start_tick * p:.3f} trajectory t={ins.duration_ticks * p:.3f} "
                         f"segments={ins.n_segments} marks={len(ins.marks)} {ins.label}")
            lines += [f"    @{m.tick * p:.3f} mark note={m.note_index} event={m.event}" for m in ins.marks]
    return "\n".join(lines) + "\n"


def dump(ir) -> str:
    if isinstance(ir, Score):
        return dump_score(ir)
    if isinstance(ir, Performance):
        return dump_performance(ir)
    if isinstance(ir, MotionProgram):
        return dump_motion(ir)
    raise TypeError(f"no dump for {type(ir).__name__}")
