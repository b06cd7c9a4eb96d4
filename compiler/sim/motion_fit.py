"""`cellocc rig fit-motion`: the controller model's dead time fitted to one logged run.

The model (compiler/sim/urscript/speed_control.py): in speed mode the arm (RTDE actual_q) is the
controller's target (target_q) `dead_time_ticks` frames late, and the target advances each frame by
the trapezoid of its speed (target_qd: the model's linear ramp). From a log of `cellocc upload --log`
(the columns contract.MOTION_COLUMNS) the fit
- finds the delay tau minimising the mean of |actual_q(t) - target_q(t - tau)|^2 [rad^2] over the rows
  where the target moves (least squares: every whole log period up to MAX_DEAD_TIME_S, then tau
  continuous, target_q linear between rows, in closed form), and rounds it to whole control ticks:
  `dead_time_ticks`, what the rig's `controller:` section holds;
- reports what the log shows beyond that: a first-order lag fitted together with the delay (the model
  has none: about 0 when it is right), the ramp rule's residual, and actual_qd against target_qd
  delayed alike.
In the model moves (movej/movel) track their target exactly, so moves in the log pull the delay
toward 0: fit a log of a spline (speedj) program.
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from compiler import contract
from compiler.errors import LogError, RigError

TIME_COLUMN = "timestamp_robot"
MAX_DEAD_TIME_S = 0.1  # the delays tried: 50 ticks, beyond any servo lag worth a model
MOVING_RAD_S = 1e-3  # a row whose target moves faster on some joint [rad/s] is fitted
MIN_MOVING_ROWS = 50
MAX_LAG_S = 0.05
LAG_FIT_MAX_ROWS = 60_000  # the lag fit's rows (2 min at 500 Hz): a diagnostic, kept cheap on long logs
# The log's 6 decimals: below this rms [rad] a residual is rounding, and a better lag fit means nothing.
LOG_ROUNDING_RMS_RAD = 5e-6
HOW_TO_LOG = "log a run with `cellocc upload SCRIPT --log run.csv` (a script compiled by this cellocc)"
_J = len(contract.JOINT_NAMES)


@dataclass(frozen=True, slots=True)
class MotionLog:
    """A run log's motion on a uniform grid of its period [s]: each array (n, 6), NaN where a package
    was dropped; time_s (n,) the robot clock."""

    path: str
    period_s: float
    time_s: NDArray[np.float64]
    target_q: NDArray[np.float64]
    actual_q: NDArray[np.float64]
    target_qd: NDArray[np.float64]
    actual_qd: NDArray[np.float64]
    speed_scaling_min: float | None
    rows: int  # rows read


def _groups(names: list[str]) -> str:
    return ", ".join(f"{f}_0..{_J - 1}" for f in names)


def read_motion_log(path: str | Path) -> MotionLog:
    """The motion columns of a run log; LogError in one line naming what is missing and how to get it."""
    p = str(path)
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            head = next(reader, None)
            if head is None:
                raise LogError("empty file: not a run log; " + HOW_TO_LOG, path=p)
            col = {name: i for i, name in enumerate(head)}
            missing = [g for g in contract.MOTION_FIELDS if any(f"{g}_{j}" not in col for j in range(_J))]
            if TIME_COLUMN not in col or missing:
                what = ([TIME_COLUMN] if TIME_COLUMN not in col else []) + ([_groups(missing)] if missing else [])
                raise LogError(f"the log has no {', '.join(what)} columns, which fit-motion fits "
                               f"(target_q against actual_q); {HOW_TO_LOG}", path=p)
            idx = [col[TIME_COLUMN]] + [col[c] for c in contract.MOTION_COLUMNS]
            scaling = col.get("speed_scaling")
            rows = [[r[i] if i < len(r) else "" for i in idx] + ([r[scaling]] if scaling is not None and
                                                                  scaling < len(r) else []) for r in reader]
    except OSError as exc:
        raise LogError(f"cannot read the log: {exc.strerror}", path=p) from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise LogError(f"not a CSV run log: {str(exc)[:80]}", path=p) from None
    if len(rows) < MIN_MOVING_ROWS:
        raise LogError(f"{len(rows)} rows: too short to fit (at least {MIN_MOVING_ROWS} moving rows)", path=p)
    width = 1 + len(contract.MOTION_COLUMNS)
    empty = [g for k, g in enumerate(contract.MOTION_FIELDS) if all(r[1 + k * _J] == "" for r in rows)]
    if empty:
        raise LogError(f"the log's {_groups(empty)} columns are empty (the script's header did not ask RTDE "
                       f"for {', '.join(empty)}): recompile the score, then {HOW_TO_LOG}", path=p)
    try:
        data = np.array([r[:width] for r in rows], dtype=float)
    except ValueError:
        for i, r in enumerate(rows):
            for name, v in zip((TIME_COLUMN, *contract.MOTION_COLUMNS), r[:width]):
                try:
                    float(v)
                except ValueError:
                    raise LogError(f"row {i + 2}: column {name} holds {v[:20]!r}, not a number", path=p) from None
        raise
    if not np.isfinite(data).all():
        raise LogError("the motion columns hold a value that is not finite", path=p)
    s_min = None
    if scaling is not None:
        try:
            s = np.array([float(r[width]) for r in rows if len(r) > width and r[width] != ""])
            s_min = float(s.min()) if len(s) else None
        except ValueError:
            s_min = None
    return _on_grid(p, data, s_min)


def _on_grid(path: str, data: NDArray[np.float64], speed_scaling_min: float | None) -> MotionLog:
    t = data[:, 0]
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise LogError(f"row {k + 3}: {TIME_COLUMN} does not increase", path=path)
    period = float(np.median(dt))
    k = np.rint((t - t[0]) / period).astype(np.int64)
    if np.any(np.diff(k) < 1) or np.abs((t - t[0]) / period - k).max() > 0.25:
        raise LogError(f"{TIME_COLUMN} is not on a steady grid (median step {period * 1e3:.3f} ms)", path=path)
    n = int(k[-1]) + 1
    if n > 2 * len(data):
        raise LogError(f"more than half the rows are missing ({len(data)} of {n} at {period * 1e3:.3f} ms): "
                       "too many dropped packages to fit", path=path)
    grid = np.full((n, data.shape[1] - 1), np.nan)
    grid[k] = data[:, 1:]
    parts = [grid[:, i * _J:(i + 1) * _J] for i in range(4)]
    return MotionLog(path, period, t[0] + np.arange(n) * period, *parts, speed_scaling_min, len(data))


@dataclass(frozen=True, slots=True)
class MotionFit:
    """What fit-motion found. Residuals are over the fitted rows, all six joints: rms and largest
    |actual_q - prediction| [rad]."""

    log: str
    rows: int
    fitted_rows: int
    log_period_s: float
    control_period_s: float
    dead_time_s: float  # the least-squares delay, continuous
    dead_time_ticks: int  # rounded to control ticks: the rig's controller.speedj_dead_time_ticks
    residual_rms_rad: float  # at dead_time_ticks
    residual_max_rad: float
    default_dead_time_ticks: int  # SpeedControlModel's default
    default_residual_rms_rad: float
    lag_s: float  # a first-order lag fitted with a delay (the model has none)
    lag_delay_s: float  # the delay fitted with it
    lag_residual_rms_rad: float
    ramp_residual_rms_rad: float | None  # target_q step - trapezoid of target_qd; None: log period != tick
    qd_residual_rms_rad_s: float  # actual_qd - target_qd delayed by dead_time_ticks
    speed_scaling_min: float | None

    def report(self) -> dict[str, Any]:
        r = asdict(self)
        return {k: (round(v, 9) if isinstance(v, float) else v) for k, v in r.items()}

    def lines(self) -> list[str]:
        ms = 1e3
        out = [f"fit-motion {self.log}: {self.fitted_rows} of {self.rows} rows fitted (the target moving), "
               f"log period {self.log_period_s * ms:.3f} ms",
               f"dead time: {self.dead_time_ticks} ticks ({self.dead_time_s * ms:.2f} ms least squares); "
               f"residual |actual_q - target_q delayed| rms {self.residual_rms_rad * ms:.4f} mrad, "
               f"max {self.residual_max_rad * ms:.4f} mrad",
               f"the model's default {self.default_dead_time_ticks} ticks: rms "
               f"{self.default_residual_rms_rad * ms:.4f} mrad",
               f"a first-order lag with the delay (not in the model): lag {self.lag_s * ms:.2f} ms after "
               f"{self.lag_delay_s * ms:.2f} ms, rms {self.lag_residual_rms_rad * ms:.4f} mrad",
               "ramp rule (target_q steps by the trapezoid of target_qd): "
               + ("not checked: the log period is not the control tick" if self.ramp_residual_rms_rad is None
                  else f"rms {self.ramp_residual_rms_rad * ms:.4f} mrad"),
               f"actual_qd against target_qd delayed alike: rms {self.qd_residual_rms_rad_s * ms:.4f} mrad/s"]
        if self.speed_scaling_min is not None and self.speed_scaling_min < 1.0:
            out.append(f"speed scaling dropped to {self.speed_scaling_min:.2f} in this run")
        if self.residual_rms_rad > LOG_ROUNDING_RMS_RAD and self.lag_residual_rms_rad < 0.5 * self.residual_rms_rad:
            out.append("warning: a first-order lag explains the log at least twice as well as the dead time "
                       "alone: the model lacks it (docs/continuous_motion.md)")
        return out


def _fitted_rows(log: MotionLog, max_shift: int) -> NDArray[np.bool_]:
    """Rows where the target moved within the last max_shift rows, and every column is present."""
    moving = np.nan_to_num(np.abs(log.target_qd).max(axis=1)) > MOVING_RAD_S
    recent = np.convolve(moving.astype(np.int64), np.ones(max_shift + 1, dtype=np.int64))[:len(moving)] > 0
    ok = recent & np.isfinite(log.actual_q).all(axis=1)
    ok[:max_shift + 1] = False  # the shifted target must exist
    return ok


def _shifted(x: NDArray[np.float64], shift: float) -> NDArray[np.float64]:
    """x (n, 6) delayed by `shift` rows, linear between rows (NaN before the start)."""
    j = int(math.floor(shift))
    f = shift - j
    out = np.full_like(x, np.nan)
    out[j:] = x[:len(x) - j]
    if f > 0:
        prev = np.full_like(x, np.nan)
        prev[j + 1:] = x[:len(x) - j - 1]
        out = (1 - f) * out + f * prev
    return out


def _residual(log: MotionLog, rows: NDArray[np.bool_], shift: float) -> NDArray[np.float64]:
    r = log.actual_q[rows] - _shifted(log.target_q, shift)[rows]
    return r[np.isfinite(r).all(axis=1)]


def _mse(r: NDArray[np.float64]) -> float:
    return float(np.mean(r * r)) if len(r) else math.inf


def _best_shift(log: MotionLog, rows: NDArray[np.bool_], max_shift: int) -> float:
    """The least-squares delay [rows]: the best whole shift, then the best point of the two cells
    around it (in a cell the residual is linear in the fraction, so its square's minimum is closed form)."""
    m = int(np.argmin([_mse(_residual(log, rows, s)) for s in range(max_shift + 1)]))
    best, best_mse = float(m), _mse(_residual(log, rows, m))
    for j in (m - 1, m):
        if j < 0 or j + 1 > max_shift:
            continue
        e = _residual_pair(log, rows, j)
        if e is None:
            continue
        r0, g = e  # residual at shift j + f: r0 + f * g
        f = float(np.clip(-np.sum(r0 * g) / max(np.sum(g * g), 1e-300), 0.0, 1.0))
        mse = _mse(r0 + f * g)
        if mse < best_mse:
            best, best_mse = j + f, mse
    return best


def _residual_pair(log: MotionLog, rows: NDArray[np.bool_], j: int):
    a = _shifted(log.target_q, j)[rows]
    b = _shifted(log.target_q, j + 1)[rows]
    act = log.actual_q[rows]
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    if not ok.any():
        return None
    return act[ok] - a[ok], a[ok] - b[ok]


def _first_order(x: NDArray[np.float64], lag_s: float, period_s: float) -> NDArray[np.float64]:
    """x (n, 6) through a first-order lag, at rest on x[0] before: y_k = y_k-1 + a (x_k - y_k-1),
    a = 1 - exp(-period / lag), as an FFT convolution with the exponential kernel (cut below 1e-12)."""
    a = 1.0 - math.exp(-period_s / lag_s) if lag_s > 0 else 1.0
    if a >= 1.0 - 1e-12:  # shorter than a row's 1e-12: no lag
        return x
    taps = min(len(x), int(math.ceil(math.log(1e-12) / math.log(1.0 - a))) + 1)
    h = a * (1.0 - a) ** np.arange(taps)
    pad = np.vstack([np.repeat(x[:1], taps, axis=0), x])
    nfft = 1 << int(len(pad) + taps - 1).bit_length()
    y = np.fft.irfft(np.fft.rfft(pad, nfft, axis=0) * np.fft.rfft(h, nfft)[:, None], nfft, axis=0)
    return y[taps:len(pad)]


def _golden_min(f, lo: float, hi: float, tol: float) -> tuple[float, float]:
    """The minimum (x, f(x)) of a unimodal f on [lo, hi], within tol; the ends are tried too."""
    g = (math.sqrt(5) - 1) / 2
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return min(((lo, f(lo)), (c, fc), (d, fd), (hi, f(hi))), key=lambda t: t[1])


def _lag_fit(log: MotionLog, rows: NDArray[np.bool_], shift: float) -> tuple[float, float, float]:
    """A delay of whole rows followed by a first-order lag, least squares over the fitted rows of the
    first LAG_FIT_MAX_ROWS: (lag [s], delay [s], rms [rad])."""
    p = log.period_s
    n = min(len(log.target_q), LAG_FIT_MAX_ROWS)
    rows = rows[:n]
    idx = np.arange(n)
    have = np.isfinite(log.target_q[:n]).all(axis=1)
    target = np.stack([np.interp(idx, idx[have], log.target_q[:n][have, j]) for j in range(_J)], axis=1)
    actual = log.actual_q[:n][rows]

    def mse(d: int, lag_s: float) -> float:
        x = _shifted(target, d)
        x[:d] = target[0]
        return _mse(actual - _first_order(x, lag_s, p)[rows])

    d0 = int(round(shift))
    best = (0.0, float(d0), mse(d0, 0.0))
    for d in range(max(0, d0 - 8), d0 + 1):
        lag, m = _golden_min(lambda lag_s: mse(d, lag_s), 0.0, MAX_LAG_S, 1e-5)
        if m < best[2]:
            best = (lag, float(d), m)
    lag_s, d, m = best
    return lag_s, d * p, math.sqrt(m)


def fit_motion(log: MotionLog, control_period_s: float) -> MotionFit:
    """Fit the dead time to `log` (and measure what the model leaves out); LogError if it barely moves."""
    from compiler.sim.urscript.speed_control import SpeedControlModel

    p = log.period_s
    max_shift = int(math.ceil(MAX_DEAD_TIME_S / p))
    rows = _fitted_rows(log, max_shift)
    if rows.sum() < MIN_MOVING_ROWS:
        raise LogError(f"the target moves (faster than {MOVING_RAD_S:g} rad/s) in {int(rows.sum())} rows, "
                       f"fewer than {MIN_MOVING_ROWS}: nothing to fit; log a run that moves", path=log.path)
    shift = _best_shift(log, rows, max_shift)
    dead_s = shift * p
    ticks = int(round(dead_s / control_period_s))
    r = _residual(log, rows, ticks * control_period_s / p)
    default = SpeedControlModel().dead_time_ticks
    r_default = _residual(log, rows, default * control_period_s / p)
    lag_s, lag_delay_s, lag_rms = _lag_fit(log, rows, shift)
    ramp = None
    if abs(p - control_period_s) < 1e-6:
        step = log.target_q[1:] - log.target_q[:-1] - p * (log.target_qd[1:] + log.target_qd[:-1]) / 2
        e = step[rows[1:]]
        e = e[np.isfinite(e).all(axis=1)]
        ramp = math.sqrt(_mse(e))
    qd = log.actual_qd[rows] - _shifted(log.target_qd, ticks * control_period_s / p)[rows]
    qd = qd[np.isfinite(qd).all(axis=1)]
    return MotionFit(log=Path(log.path).name, rows=log.rows, fitted_rows=len(r), log_period_s=p,
                     control_period_s=control_period_s, dead_time_s=dead_s, dead_time_ticks=ticks,
                     residual_rms_rad=math.sqrt(_mse(r)), residual_max_rad=float(np.abs(r).max()),
                     default_dead_time_ticks=default, default_residual_rms_rad=math.sqrt(_mse(r_default)),
                     lag_s=lag_s, lag_delay_s=lag_delay_s, lag_residual_rms_rad=lag_rms,
                     ramp_residual_rms_rad=ramp, qd_residual_rms_rad_s=math.sqrt(_mse(qd)),
                     speed_scaling_min=log.speed_scaling_min)


# -- writing the rig -------------------------------------------------------------------------------
_HEAD = "# --- the controller model (written by `cellocc rig fit-motion`; docs/continuous_motion.md) ---\n"
_CELLO_HEAD = "# --- fitted geometry"


def controller_section(fit: MotionFit) -> dict[str, Any]:
    return {"speedj_dead_time_ticks": fit.dead_time_ticks,
            "fitted_by": f"cellocc rig fit-motion {fit.log}",
            "fit": {"residual_rms_rad": round(fit.residual_rms_rad, 9),
                    "residual_max_rad": round(fit.residual_max_rad, 9),
                    "dead_time_s": round(fit.dead_time_s, 6), "rows": fit.fitted_rows}}


def controller_rig_text(text: str, fit: MotionFit) -> str:
    """The rig file's `text` with its `controller:` section replaced (or inserted before the fitted
    cello geometry, else at the end)."""
    import yaml

    lines = text.splitlines(keepends=True)
    out, skip = [], False
    for line in lines:
        if line == _HEAD or re.match(r"controller:", line):
            skip = True
            continue
        if skip and line.strip() and not line[0].isspace():
            skip = False
        if not skip:
            out.append(line)
    body = _HEAD + yaml.safe_dump({"controller": controller_section(fit)}, sort_keys=False,
                                  default_flow_style=None, width=120)
    kept = "".join(out)
    cut = kept.find(_CELLO_HEAD)
    if cut < 0:
        m = re.search(r"^cello:", kept, flags=re.M)
        cut = m.start() if m else -1
    if cut < 0:
        return kept.rstrip("\n") + "\n\n" + body
    return kept[:cut].rstrip("\n") + "\n\n" + body + "\n" + kept[cut:]


def write_controller_section(out: str | Path, source: str | Path, fit: MotionFit) -> None:
    """Write the rig `source` with the fit's `controller:` section to `out`; the new text must load as
    a rig (RigError naming the key) before it replaces `out`, in one atomic rename."""
    from compiler import strict_yaml
    from compiler.fsutil import write_atomic
    from compiler.rig import MAX_DEPTH, MAX_NODES, rig_from_dict

    try:
        text = Path(source).read_text()
    except OSError as exc:
        raise RigError(f"cannot read rig file: {exc.strerror}", path=str(source)) from None
    new = controller_rig_text(text, fit)
    rig_from_dict(strict_yaml.load(new, max_depth=MAX_DEPTH, max_nodes=MAX_NODES), path=str(out))
    write_atomic(out, new)
