"""``control.correct``: an online correction of the yaw/pitch command from the deviation observed.

The robot does not go where its model says: a winder radius off by a few percent, a tendon that
crept, an IK table's interpolation.  The paper's framework closes the loop from desired to actual
trajectories "for further adjustments, reducing deviations" (its section on configurations to
movements).  This node makes the adjustment: the command sent to the IK is the desired angle plus a
correction ``c`` learned from the tracking error e = desired - actual, with one of two methods:

* ``integral``: ``c += gain * e * dt`` every sample (``gain`` in 1/s), so a constant offset or a
  slow drift is taken out whatever the trajectory.  Anti-windup by clamping: ``c`` never leaves
  [-max_correction, max_correction], and an error pushing further into the limit adds nothing.
* ``learning``: iterative learning control over the laps of a repeating trajectory, the P-type law
  of Arimoto, Kawamura and Miyazaki (1984, "Bettering operation of robots by learning", Journal of
  Robotic Systems 1(2), 123-140): the correction at phase p in lap k + 1 is the one in lap k plus
  ``learning_gain`` L times the error at phase p in lap k,
  ``c[k+1](p) = Q(c[k](p) + L e[k](p))``, on a grid of ``bins`` phases (linear interpolation
  between them; each bin learns the weighted mean of the errors near it).  For a plant of gain g
  from command to actual the error shrinks by ``|1 - L g|`` per lap: it converges for
  ``0 < L < 2 / g`` (``plant_gain`` g, the nominal 1 by default, sets the check), with
  any offset and a gain error taken out entirely.  ``q_cutoff`` is the robustness filter Q
  (Bristow, Tharayil and Alleyne 2006, "A survey of iterative learning control", IEEE Control
  Systems Magazine 26(3)): a zero-phase Gaussian low-pass over the lap, -3 dB at that harmonic of
  the lap frequency, which keeps learning stable where the plant's high-frequency response is
  unknown, at the cost of not learning above the cutoff.  Learning needs a path that repeats
  (``trajectory.path`` with ``repeat``): a lap is learned when the next one begins.

**Pairing.**  The measurement that arrives at a compute is the effect of the command sent
``delay`` computes before (1 in a loop closed by a ``delay: 1`` wire, the board's reply a tick
later): the node pairs each actual with the desired, phase and lap of that command, so the error is
the true tracking error and the learned correction sits at the phase of the command that caused it.
The first laps of a learning run are uncorrected: the lap before ``engage_lap`` (default lap 0)
measures the deviation "before".

**Safety.**  The correction is clamped to ``max_correction`` (deg) per axis; an error larger than
``max_error`` (a sensor glitch, a lost board) or not finite is not learned from (counted in
``rejected``, warned once per burst); ``hold`` freezes learning (a stale reading, an unreachable
target).  The command is always the desired (finite, checked) plus a bounded correction: finite.

The deviation before and after is reported per lap (RMS of the paired error's norm): ``rms_before``
over the laps before ``engage_lap`` (or lap 0), ``rms_after`` over the last completed lap.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from flowgraph.node import Input, Node, Output, Param

__all__ = ["Correct", "LearningTable", "q_filter"]

METHODS = ("integral", "learning")


def q_filter(table: np.ndarray, cutoff: float) -> np.ndarray:
    """A zero-phase Gaussian low-pass over a periodic table (rows: phase bins), -3 dB at harmonic ``cutoff``.

    Harmonic h of the lap is scaled by ``exp(-ln 2 / 2 * (h / cutoff)**2)``: 1 at h = 0 (the mean
    passes), 1/sqrt(2) at the cutoff.  ``cutoff`` <= 0: the table unchanged.

    Examples
    --------
    >>> x = np.linspace(0, 1, 64, endpoint=False)
    >>> table = np.column_stack([np.sin(2 * np.pi * x), np.sin(2 * np.pi * 20 * x)])
    >>> out = q_filter(table, 2.0)
    >>> bool(np.allclose(out[:, 0], table[:, 0] * np.exp(-np.log(2) / 2 / 4)))   # harmonic 1 nearly passes
    True
    >>> float(np.abs(out[:, 1]).max()) < 1e-6                                   # harmonic 20 is gone
    True
    """
    if cutoff <= 0:
        return table
    spectrum = np.fft.rfft(table, axis=0)
    h = np.arange(spectrum.shape[0], dtype=float)
    gain = np.exp(-math.log(2.0) / 2.0 * (h / cutoff) ** 2)
    return np.fft.irfft(spectrum * gain[:, None], n=table.shape[0], axis=0)


class LearningTable:
    """The P-type ILC memory: a correction (yaw, pitch) per phase bin, and the errors of the lap running.

    :meth:`at` is the correction at a phase (linear between bins, periodic); :meth:`learn` adds one
    paired error at the phase of its command; :meth:`end_lap` applies ``c = clip(Q(c + L e))`` and
    clears the errors, where ``e`` of a bin is the weighted mean of the errors near it (bins no sample
    reached take their neighbours' update, interpolated round the lap).

    Examples
    --------
    >>> tab = LearningTable(bins=4, gain=0.5, limit=10.0)
    >>> for p in (0.0, 0.25, 0.5, 0.75):
    ...     tab.learn(p, np.array([2.0, -4.0]))
    >>> tab.end_lap(applied=True)
    >>> tab.at(0.125).tolist()
    [1.0, -2.0]
    """

    def __init__(self, bins: int, gain: float, limit: float, cutoff: float = 0.0):
        self.bins = bins
        self.gain = gain
        self.limit = limit
        self.cutoff = cutoff
        self.table = np.zeros((bins, 2))
        self._weights = np.zeros(bins)
        self._sums = np.zeros((bins, 2))

    def _where(self, phase: float) -> tuple[int, int, float]:
        x = (phase % 1.0) * self.bins
        j = int(math.floor(x))
        w = x - j
        j %= self.bins
        return j, (j + 1) % self.bins, w

    def at(self, phase: float) -> np.ndarray:
        j0, j1, w = self._where(phase)
        return (1.0 - w) * self.table[j0] + w * self.table[j1]

    def learn(self, phase: float, error: np.ndarray) -> None:
        j0, j1, w = self._where(phase)
        for j, weight in ((j0, 1.0 - w), (j1, w)):
            if weight > 0.0:
                self._weights[j] += weight
                self._sums[j] += weight * error

    def end_lap(self, applied: bool) -> None:
        """Learn the lap just ended: ``applied`` says whether the table was in use during it (else from zero)."""
        seen = self._weights > 0.0
        base = self.table if applied else np.zeros_like(self.table)
        update = np.zeros_like(self.table)
        if np.any(seen):
            update[seen] = self.gain * (self._sums[seen] / self._weights[seen, None])
            if not np.all(seen):         # bins no sample reached: their neighbours' update, interpolated round the lap
                grid = np.arange(self.bins) / self.bins
                for axis in range(2):
                    update[~seen, axis] = np.interp(grid[~seen], grid[seen], update[seen, axis], period=1.0)
        self.table = np.clip(q_filter(base + update, self.cutoff), -self.limit, self.limit)
        self._weights[:] = 0.0
        self._sums[:] = 0.0


class _LapStats:
    __slots__ = ("n", "sq")

    def __init__(self) -> None:
        self.n, self.sq = 0, 0.0

    def rms(self) -> float:
        return math.sqrt(self.sq / self.n) if self.n else math.nan


class Correct(Node):
    """The command corrected online from the observed deviation: desired + an integral or a learned (ILC) correction.

    Inputs per tick: the desired yaw and pitch (``trajectory.path``), the actual ones (measured:
    ``kinematics.forward`` of the board's positions, wired back with ``delay: 1``), ``time`` and,
    for ``learning``, the path's ``lap`` and ``phase``.  Outputs the command to send to the IK
    (``yaw``, ``pitch``), the correction in it, and the deviation before and after.

    ``method: integral``: the correction integrates the error (``gain``, 1/s), clamped to
    ``max_correction`` (anti-windup).  ``method: learning``: P-type iterative learning control over
    the laps of a repeating path (Arimoto): each lap's correction at phase p is the previous lap's
    plus ``learning_gain`` times the error there, on ``bins`` phase bins, optionally low-passed
    (``q_cutoff``).  Each measurement is paired with the command sent ``delay`` computes before.
    An error beyond ``max_error`` or not finite is not learned from; ``hold`` freezes learning.
    """

    type_name = "control.correct"
    method = Param(type=str, choices=METHODS, doc="integral: integrate the error; learning: ILC over repeated laps")
    gain = Param(5.0, type=float, unit="1/s", doc="integral: correction per second per degree of error")
    learning_gain = Param(0.8, type=float, doc="learning: L, the part of a lap's error added to the next lap's "
                                               "correction; converges for 0 < L < 2 / plant_gain")
    plant_gain = Param(1.0, type=float, doc="learning: the nominal gain from command to actual (checks L's range)")
    bins = Param(100, type=int, doc="learning: phase bins per lap")
    q_cutoff = Param(0.0, type=float, doc="learning: the Q filter's -3 dB harmonic of the lap (0: no filter)")
    max_correction = Param(10.0, type=float, unit="deg", doc="the correction's limit per axis (the command never "
                                                             "leaves desired +- this)")
    max_error = Param(30.0, type=float, unit="deg", doc="a larger error is a bad measurement: not learned from")
    delay = Param(1, type=int, doc="computes from a command to the measurement of its effect (1: a delay-1 loop)")
    engage_lap = Param(0, type=int, doc="laps before this one run uncorrected (measure the deviation before)")

    desired_yaw = Input(type=float, unit="deg", doc="desired yaw (trajectory.path's yaw)")
    desired_pitch = Input(type=float, unit="deg", doc="desired pitch")
    actual_yaw = Input(None, type=float, unit="deg", doc="measured yaw, the effect of the command `delay` computes ago")
    actual_pitch = Input(None, type=float, unit="deg", doc="measured pitch")
    time = Input(type=float, unit="s", doc="the time (core.timer's elapsed): integral steps, recomputes")
    lap = Input(0, type=int, doc="the path's lap (trajectory.path's lap)")
    phase = Input(None, type=float, doc="the path's phase in its lap, 0..1 (trajectory.path's phase): learning")
    hold = Input(False, type=bool, doc="true: learn nothing from this measurement (stale, unreachable)")

    yaw = Output(type=float, unit="deg", doc="the corrected yaw command (to kinematics.realtime_ik's alpha)")
    pitch = Output(type=float, unit="deg", doc="the corrected pitch command")
    correction_yaw = Output(type=float, unit="deg", doc="the correction applied to yaw (command - desired)")
    correction_pitch = Output(type=float, unit="deg", doc="the correction applied to pitch")
    error_yaw = Output(type=float, unit="deg", doc="the paired error now, desired - actual (NaN: none)")
    error_pitch = Output(type=float, unit="deg", doc="the paired pitch error now")
    saturated = Output(type=bool, doc="the correction is at max_correction on some axis")
    rms_before = Output(type=float, unit="deg", doc="RMS deviation before correcting: the laps before engage_lap "
                                                    "(or lap 0)")
    rms_after = Output(type=float, unit="deg", doc="RMS deviation in the last completed corrected lap (NaN: none yet)")
    lap_rms = Output(type=list[float], unit="deg", doc="RMS deviation of each lap (the last: the one running)")
    laps = Output(type=int, doc="laps completed")
    rejected = Output(type=int, doc="measurements not learned from (not finite, beyond max_error)")
    learned = Output(type=np.ndarray, unit="deg", doc="learning: the correction table, bins x (yaw, pitch); "
                                                      "integral: 1 x 2, the integrator")
    report = Output(type=str, doc="the deviation before and after, in words")

    def setup(self) -> None:
        p = self.params
        if p["method"] not in METHODS:
            raise ValueError(f"param 'method': expected one of {', '.join(METHODS)}, got {p['method']!r}")
        if not (math.isfinite(p["max_correction"]) and p["max_correction"] >= 0):
            raise ValueError(f"param 'max_correction': expected a finite angle >= 0 (deg), got {p['max_correction']}")
        if not p["max_error"] > 0:
            raise ValueError(f"param 'max_error': expected > 0 (deg), got {p['max_error']}")
        if p["delay"] < 1:
            raise ValueError(f"param 'delay': expected >= 1 compute (a measurement follows its command), got {p['delay']}")
        if p["engage_lap"] < 0:
            raise ValueError(f"param 'engage_lap': expected >= 0, got {p['engage_lap']}")
        if p["method"] == "integral":
            if not (math.isfinite(p["gain"]) and p["gain"] >= 0):
                raise ValueError(f"param 'gain': expected a finite gain >= 0 (1/s), got {p['gain']}")
        else:
            if p["bins"] < 2:
                raise ValueError(f"param 'bins': expected at least 2 phase bins, got {p['bins']}")
            if not (math.isfinite(p["plant_gain"]) and p["plant_gain"] > 0):
                raise ValueError(f"param 'plant_gain': expected > 0, got {p['plant_gain']}")
            limit = 2.0 / p["plant_gain"]
            if not 0 < p["learning_gain"] < limit:
                raise ValueError(f"param 'learning_gain': L must be in (0, 2 / plant_gain) = (0, {limit:g}) for the "
                                 f"learning to converge, got {p['learning_gain']}")
            if not (math.isfinite(p["q_cutoff"]) and p["q_cutoff"] >= 0):
                raise ValueError(f"param 'q_cutoff': expected a harmonic >= 0 (0: no filter), got {p['q_cutoff']}")
        self.limit = float(p["max_correction"])
        self.table = (LearningTable(p["bins"], p["learning_gain"], self.limit, p["q_cutoff"])
                      if p["method"] == "learning" else None)
        self.integral = np.zeros(2)
        #: commands waiting for their measurement: (time, desired (2,), phase, lap number, correction (2,))
        self._sent: deque[tuple[float, np.ndarray, float, int, np.ndarray]] = deque()
        self._time: float | None = None          # the last compute's time
        self._undo: tuple | None = None          # state before the last compute (a recompute restores it)
        self._lap_number = 0                     # laps counted by this node (lap input changes, phase wraps)
        self._lap_input: int | None = None
        self._phase: float | None = None
        self._stats: dict[int, _LapStats] = {}
        self._learning_lap = 0                   # the lap whose errors the table is collecting
        self._rejected = 0
        self._burst = False

    # -- every tick --------------------------------------------------------------------------------
    def compute(self, desired_yaw: float, desired_pitch: float, actual_yaw: Any, actual_pitch: Any, time: float,
                lap: int, phase: Any, hold: bool) -> dict[str, Any]:
        p = self.params
        desired = np.array([float(desired_yaw), float(desired_pitch)])
        if not np.all(np.isfinite(desired)):
            raise ValueError(f"input 'desired_yaw'/'desired_pitch': the desired angles must be finite, got "
                             f"({desired[0]}, {desired[1]})")
        now = float(time)
        if not math.isfinite(now):
            raise ValueError(f"input 'time': expected a finite number of seconds, got {time}")
        if p["method"] == "learning" and phase is None:
            raise ValueError("input 'phase': the learning method needs the path's phase (wire trajectory.path's phase)")
        ph = 0.0 if phase is None else float(phase)
        if not math.isfinite(ph):
            raise ValueError(f"input 'phase': expected a finite phase (0..1), got {phase}")
        if self._time is not None and now == self._time and self._undo is not None:
            self._restore()                      # a second compute in one tick: do it again, not twice
        elif self._time is not None and now < self._time:
            self.warn(f"time went back from {self._time:g} s to {now:g} s: the commands awaiting a measurement "
                      f"are dropped (what was learned is kept)")
            self._sent.clear()
        self._undo = self._snapshot()
        dt = 0.0 if self._time is None else max(0.0, now - self._time)
        self._time = now

        error = self._pair(actual_yaw, actual_pitch, bool(hold), dt)
        self._count_lap(lap, ph)
        self._end_laps()
        engaged = self._lap_number >= p["engage_lap"]
        if not engaged:
            correction = np.zeros(2)
        elif self.table is not None:
            correction = self.table.at(ph)
        else:
            correction = self.integral.copy()
        correction = np.clip(correction, -self.limit, self.limit)
        self._sent.append((now, desired, ph, self._lap_number, correction))
        command = desired + correction
        return self._outputs(command, correction, error)

    def _pair(self, actual_yaw: Any, actual_pitch: Any, hold: bool, dt: float) -> np.ndarray:
        """Pair the measurement with the command it answers; learn from the error; return it (NaN: none)."""
        d = self.params["delay"]
        if len(self._sent) < d:
            return np.full(2, np.nan)             # nothing sent that long ago: the measurement is the initial value
        while len(self._sent) > d:
            self._sent.popleft()                 # commands whose measurement never came (recomputes, a restart)
        _, desired, ph, number, _ = self._sent.popleft()
        if actual_yaw is None or actual_pitch is None:
            return np.full(2, np.nan)
        error = desired - np.array([float(actual_yaw), float(actual_pitch)])
        if not np.all(np.isfinite(error)) or float(np.max(np.abs(error))) > self.params["max_error"]:
            self._rejected += 1
            if not self._burst:
                self.warn(f"measurement ({actual_yaw}, {actual_pitch}) deg rejected: "
                          + ("not finite" if not np.all(np.isfinite(error)) else
                             f"an error of {float(np.max(np.abs(error))):.3g} deg is beyond max_error "
                             f"{self.params['max_error']:g} deg") + " (not learned from; see 'rejected')")
            self._burst = True
            return np.full(2, np.nan)
        self._burst = False
        stats = self._stats.setdefault(number, _LapStats())
        stats.n += 1
        stats.sq += float(error @ error)
        if hold or (self.table is None and number < self.params["engage_lap"]):
            return error                         # held, or the integrator not engaged yet: nothing learned
        if self.table is not None:
            self._collect_until(number)
            self.table.learn(ph, error)
        else:
            self.integral = np.clip(self.integral + self.params["gain"] * error * dt, -self.limit, self.limit)
        return error

    def _count_lap(self, lap: int, phase: float) -> None:
        """A new lap when the lap input changes or the phase wraps around (from near 1 to near 0)."""
        lap = int(lap)
        if self._lap_input is not None and (lap != self._lap_input or phase < self._phase - 0.5):
            self._lap_number += 1
        self._lap_input, self._phase = lap, phase

    def _collect_until(self, number: int) -> None:
        """Errors of lap ``number`` arrive: end the laps before it first (a long delay pairs late)."""
        while self._learning_lap < number:
            self._finish_learning_lap()

    def _end_laps(self) -> None:
        """End every lap whose commands have all been measured, before the command of a new lap is chosen."""
        if self.table is None:
            return
        waiting = min((s[3] for s in self._sent), default=self._lap_number)
        while self._learning_lap < min(waiting, self._lap_number):
            self._finish_learning_lap()

    def _finish_learning_lap(self) -> None:
        self.table.end_lap(applied=self._learning_lap >= self.params["engage_lap"])
        self._learning_lap += 1

    # -- recomputes ----------------------------------------------------------------------------------
    def _snapshot(self) -> tuple:
        table = None if self.table is None else (self.table.table.copy(), self.table._weights.copy(),
                                                 self.table._sums.copy())
        stats = {k: (s.n, s.sq) for k, s in self._stats.items()}
        return (self._time, list(self._sent), self.integral.copy(), table, self._lap_number, self._lap_input,
                self._phase, stats, self._learning_lap, self._rejected, self._burst)

    def _restore(self) -> None:
        (self._time, sent, self.integral, table, self._lap_number, self._lap_input, self._phase, stats,
         self._learning_lap, self._rejected, self._burst) = self._undo
        self._sent = deque(sent)
        if table is not None:
            self.table.table, self.table._weights, self.table._sums = table
        self._stats = {}
        for k, (n, sq) in stats.items():
            s = self._stats[k] = _LapStats()
            s.n, s.sq = n, sq

    # -- outputs -------------------------------------------------------------------------------------
    def _before_after(self) -> tuple[float, float, int, int]:
        """RMS before (the uncorrected laps), after (the last completed corrected lap), and which laps."""
        first = max(self.params["engage_lap"], 1)
        before = _LapStats()
        for k, s in self._stats.items():
            if k < first:
                before.n += s.n
                before.sq += s.sq
        done = [k for k in self._stats if first <= k < self._lap_number and self._stats[k].n]
        last = max(done) if done else -1
        return before.rms(), (self._stats[last].rms() if done else math.nan), first, last

    def _outputs(self, command: np.ndarray, correction: np.ndarray, error: np.ndarray) -> dict[str, Any]:
        before, after, first, last = self._before_after()
        if self.table is not None:
            learned = self.table.table.copy()
        else:
            learned = self.integral.reshape(1, 2).copy()
        learned.flags.writeable = False
        method = self.params["method"]
        laps_before = "lap 0" if first == 1 else f"laps 0-{first - 1}"
        text = f"control.correct ({method}): RMS deviation {before:.3g} deg in {laps_before} (uncorrected)"
        if math.isfinite(after):
            ratio = before / after if after > 0 else math.inf
            text += f", {after:.3g} deg in lap {last}: {ratio:.3g}x smaller"
        else:
            text += ", no corrected lap completed yet"
        peak = float(np.max(np.abs(learned))) if learned.size else 0.0
        text += f"; correction up to {peak:.3g} deg of {self.limit:g}"
        if self._rejected:
            text += f"; {self._rejected} measurement(s) rejected"
        return {"yaw": float(command[0]), "pitch": float(command[1]), "correction_yaw": float(correction[0]),
                "correction_pitch": float(correction[1]), "error_yaw": float(error[0]), "error_pitch": float(error[1]),
                "saturated": bool(self.limit > 0 and np.any(np.abs(correction) >= self.limit)),
                "rms_before": before, "rms_after": after,
                "lap_rms": [self._stats[k].rms() for k in sorted(self._stats)], "laps": self._lap_number,
                "rejected": self._rejected, "learned": learned, "report": text}
