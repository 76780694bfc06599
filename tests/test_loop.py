"""Tests of the tick loop (flowgraph.loop.run_loop) with a fake clock and a fake sleep.

Nothing here sleeps for real: time is a number that the fake graph's ``tick``
(its "work") and the fake ``sleep`` advance, so pacing is checked exactly.
"""
from __future__ import annotations

import math

import pytest

import flowgraph
from flowgraph.loop import LoopStats, run_loop

START = 1000.0   # the fake clock does not start at 0, so "deadline = k / rate" would be wrong


class FakeTime:
    def __init__(self, start: float = START):
        self.now = start
        self.sleeps: list[float] = []

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0, f"negative sleep {seconds}"
        self.sleeps.append(seconds)
        self.now += seconds


class FakeGraph:
    """Records each tick's dt and start time; tick k 'works' for work[k] seconds."""

    def __init__(self, time: FakeTime, work=(), interrupt_at: int | None = None):
        self.time = time
        self.work = list(work)
        self.interrupt_at = interrupt_at
        self.dts: list = []
        self.starts: list[float] = []

    def tick(self, dt):
        k = len(self.dts)
        if k == self.interrupt_at:
            raise KeyboardInterrupt
        self.dts.append(dt)
        self.starts.append(self.time.now)
        self.time.now += self.work[k] if k < len(self.work) else 0.0


def run(time: FakeTime, graph: FakeGraph, **kw) -> LoopStats:
    return run_loop(graph, clock=time.clock, sleep=time.sleep, **kw)


# --------------------------------------------------------------------------
# Pacing
# --------------------------------------------------------------------------

def test_fixed_rate_deadlines_do_not_drift_when_tick_times_vary():
    t = FakeTime()
    work = [0.010, 0.050, 0.000, 0.090, 0.030, 0.001]
    g = FakeGraph(t, work)
    stats = run(t, g, ticks=6, rate=10.0)
    # every tick starts exactly on start + k / rate, whatever the previous tick took
    assert g.starts == pytest.approx([START + k * 0.1 for k in range(6)], abs=1e-9)
    # sleep after tick k = its deadline minus the time it ended
    assert t.sleeps == pytest.approx([0.1 - w for w in work[:5]], abs=1e-9)
    # after k ticks, work + sleeps add up to exactly k periods
    for k in range(1, 6):
        assert sum(work[:k]) + sum(t.sleeps[:k]) == pytest.approx(k / 10.0, abs=1e-9)
    assert stats.ticks == 6
    assert stats.slow_ticks == 0
    assert not stats.interrupted


def test_no_sleep_after_the_last_tick():
    t = FakeTime()
    g = FakeGraph(t, [0.01] * 3)
    stats = run(t, g, ticks=3, rate=20.0)
    assert len(t.sleeps) == 2
    assert stats.elapsed == pytest.approx(2 * 0.05 + 0.01)


def test_long_run_stays_on_the_absolute_schedule():
    # 1000 ticks at 100 Hz with work that varies: the last tick starts at start + 999 / 100,
    # not later by an accumulated error (sleeps are computed from absolute deadlines).
    t = FakeTime()
    work = [0.001 * (k % 7) for k in range(1000)]
    g = FakeGraph(t, work)
    stats = run(t, g, ticks=1000, rate=100.0)
    assert g.starts[-1] == pytest.approx(START + 9.99, abs=1e-6)
    assert stats.slow_ticks == 0


def test_slow_tick_is_counted_reported_and_the_schedule_restarts_without_burst():
    t = FakeTime()
    g = FakeGraph(t, [0.02, 0.25, 0.02, 0.02, 0.02])
    slow: list[tuple[int, float, float]] = []
    stats = run(t, g, ticks=5, rate=10.0, on_slow=lambda k, took, late: slow.append((k, took, late)))
    assert stats.slow_ticks == 1
    # tick 1 started at 0.1 and took 0.25: it ended 0.15 past its deadline of 0.2
    assert slow == [(1, pytest.approx(0.25), pytest.approx(0.15))]
    # tick 1 ended at 0.35 (its period ended at 0.2): tick 2 starts at once, then one period
    # after that, and so on; no burst of back-to-back ticks to catch up with 0.2 and 0.3
    assert g.starts == pytest.approx([START + x for x in (0.0, 0.1, 0.35, 0.45, 0.55)], abs=1e-9)
    assert t.sleeps == pytest.approx([0.08, 0.08, 0.08], abs=1e-9)   # none after the slow or the last tick
    assert stats.worst_tick == pytest.approx(0.25)


def test_a_tick_late_by_less_than_a_period_keeps_the_schedule():
    # jitter (a preempted tick) must not cost rate: the next tick starts at once, then the
    # schedule goes on from the start as if nothing happened
    t = FakeTime()
    g = FakeGraph(t, [0.02, 0.15, 0.02, 0.02, 0.02])
    slow: list[int] = []
    stats = run(t, g, ticks=5, rate=10.0, on_slow=lambda k, took, late: slow.append(k))
    assert slow == [1] and stats.slow_ticks == 1
    assert g.starts == pytest.approx([START + x for x in (0.0, 0.1, 0.25, 0.3, 0.4)], abs=1e-9)
    assert t.sleeps == pytest.approx([0.08, 0.03, 0.08], abs=1e-9)


def test_each_slow_tick_is_reported_once_including_the_last():
    t = FakeTime()
    g = FakeGraph(t, [0.2, 0.0, 0.3])
    slow: list[int] = []
    stats = run(t, g, ticks=3, rate=10.0, on_slow=lambda k, took, late: slow.append(k))
    assert slow == [0, 2]
    assert stats.slow_ticks == 2


def test_slow_ticks_without_on_slow_callback_are_still_counted():
    t = FakeTime()
    g = FakeGraph(t, [0.5, 0.5])
    stats = run(t, g, ticks=2, rate=10.0)
    assert stats.slow_ticks == 2
    assert t.sleeps == []


def test_on_tick_runs_after_each_tick_and_its_time_counts_as_work():
    t = FakeTime()
    g = FakeGraph(t, [0.01] * 3)
    seen: list[tuple[int, int]] = []

    def on_tick(k):
        seen.append((k, len(g.dts)))
        t.now += 0.02          # printing takes time too

    stats = run(t, g, ticks=3, rate=10.0, on_tick=on_tick)
    assert seen == [(0, 1), (1, 2), (2, 3)]
    assert stats.worst_tick == pytest.approx(0.03)
    assert t.sleeps == pytest.approx([0.07, 0.07])


def test_without_rate_there_is_no_sleep():
    t = FakeTime()
    g = FakeGraph(t, [0.1, 0.2, 0.3])
    stats = run(t, g, ticks=3)
    assert t.sleeps == []
    assert stats.elapsed == pytest.approx(0.6)
    assert stats.target_rate is None


# --------------------------------------------------------------------------
# Stopping
# --------------------------------------------------------------------------

def test_ticks_none_runs_until_should_stop():
    t = FakeTime()
    g = FakeGraph(t)
    calls = []

    def should_stop():
        calls.append(len(g.dts))
        return len(g.dts) >= 7

    stats = run(t, g, ticks=None, should_stop=should_stop)
    assert stats.ticks == 7
    assert len(g.dts) == 7
    assert calls == [1, 2, 3, 4, 5, 6, 7]     # polled after every tick
    assert not stats.interrupted


def test_should_stop_ends_a_paced_run_without_a_final_sleep():
    t = FakeTime()
    g = FakeGraph(t, [0.01] * 10)
    stats = run(t, g, ticks=None, rate=10.0, should_stop=lambda: len(g.dts) == 3)
    assert stats.ticks == 3
    assert len(t.sleeps) == 2


def test_ticks_zero_runs_nothing():
    t = FakeTime()
    g = FakeGraph(t)
    stats = run(t, g, ticks=0, rate=10.0)
    assert g.dts == []
    assert stats.ticks == 0
    assert stats.achieved_rate == 0.0


def test_keyboard_interrupt_inside_a_tick_stops_the_loop():
    t = FakeTime()
    g = FakeGraph(t, [0.01] * 10, interrupt_at=3)
    stats = run(t, g, ticks=None, rate=10.0)
    assert stats.interrupted is True
    assert stats.ticks == 3          # the interrupted tick is not counted
    assert len(g.dts) == 3
    assert stats.elapsed == pytest.approx(0.3)


def test_keyboard_interrupt_during_sleep_stops_the_loop():
    t = FakeTime()
    g = FakeGraph(t, [0.01] * 10)

    def sleep(s):
        if len(g.dts) == 2:
            raise KeyboardInterrupt
        t.sleep(s)

    stats = run_loop(g, ticks=10, rate=10.0, clock=t.clock, sleep=sleep)
    assert stats.interrupted is True
    assert stats.ticks == 2


def test_keyboard_interrupt_in_on_tick_stops_the_loop():
    t = FakeTime()
    g = FakeGraph(t)

    def on_tick(k):
        if k == 4:
            raise KeyboardInterrupt

    stats = run(t, g, ticks=100, on_tick=on_tick)
    assert stats.interrupted is True
    assert stats.ticks == 4


def test_other_exceptions_propagate():
    t = FakeTime()

    class Boom:
        def tick(self, dt):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        run_loop(Boom(), ticks=3, clock=t.clock, sleep=t.sleep)


# --------------------------------------------------------------------------
# dt
# --------------------------------------------------------------------------

def test_dt_is_the_nominal_period_with_a_rate_even_for_slow_ticks():
    t = FakeTime()
    g = FakeGraph(t, [0.01, 0.2, 0.01])
    run(t, g, ticks=3, rate=20.0)
    assert g.dts == [0.05, 0.05, 0.05]


def test_given_dt_wins_over_the_rate():
    t = FakeTime()
    g = FakeGraph(t)
    run(t, g, ticks=3, rate=20.0, dt=0.01)
    assert g.dts == [0.01, 0.01, 0.01]


def test_given_dt_without_rate():
    t = FakeTime()
    g = FakeGraph(t)
    run(t, g, ticks=2, dt=0.25)
    assert g.dts == [0.25, 0.25]


def test_no_rate_no_dt_lets_the_graph_measure_wall_time():
    t = FakeTime()
    g = FakeGraph(t)
    run(t, g, ticks=2)
    assert g.dts == [None, None]


def test_real_graph_timer_gets_the_given_dt():
    g = flowgraph.load("flowgraph: 1\nnodes:\n  t: {type: core.timer}\n")
    t = FakeTime()
    stats = run_loop(g, ticks=4, rate=50.0, clock=t.clock, sleep=t.sleep)
    assert stats.ticks == 4
    assert g.get("t.ticks") == 4
    assert g.get("t.elapsed") == pytest.approx(4 * 0.02)
    assert t.sleeps == pytest.approx([0.02] * 3)
    g.close()


# --------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------

def test_achieved_rate_of_a_run_on_schedule_is_the_target_rate():
    # 5 ticks at 10 Hz end 0.4 s + the last tick's work after the start; the rate is still
    # 10 Hz (not 5 / 0.43 = 11.6 Hz), since the last period is the last tick's too.
    t = FakeTime()
    g = FakeGraph(t, [0.01, 0.02, 0.03, 0.02, 0.03])
    stats = run(t, g, ticks=5, rate=10.0)
    assert stats.elapsed == pytest.approx(0.43)
    assert stats.achieved_rate == pytest.approx(10.0)
    assert stats.worst_tick == pytest.approx(0.03)
    assert stats.target_rate == 10.0


def test_achieved_rate_counts_slow_ticks():
    t = FakeTime()
    g = FakeGraph(t, [0.0, 0.5, 0.0, 0.0])
    stats = run(t, g, ticks=4, rate=10.0)
    # 0.1 (tick 0) + 0.5 (slow tick 1, restart) + 0.1 + 0.1 = 0.8 s scheduled
    assert stats.achieved_rate == pytest.approx(4 / 0.8)
    assert stats.slow_ticks == 1


def test_achieved_rate_without_rate_is_ticks_over_elapsed():
    t = FakeTime()
    g = FakeGraph(t, [0.1, 0.2, 0.2])
    stats = run(t, g, ticks=3)
    assert stats.achieved_rate == pytest.approx(3 / 0.5)
    assert stats.worst_tick == pytest.approx(0.2)


def test_as_dict_fields():
    t = FakeTime()
    g = FakeGraph(t, [0.01, 0.0125, 0.01, 0.0, 0.0])
    stats = run(t, g, ticks=5, rate=10.0)
    d = stats.as_dict()
    assert d == {"ticks": 5, "elapsed_s": pytest.approx(0.4), "achieved_rate_hz": pytest.approx(10.0),
                 "target_rate_hz": 10.0, "worst_tick_ms": pytest.approx(12.5), "p50_tick_ms": pytest.approx(10.0),
                 "p99_tick_ms": pytest.approx(12.5), "slow_ticks": 0, "interrupted": False}
    assert list(d) == ["ticks", "elapsed_s", "achieved_rate_hz", "target_rate_hz", "worst_tick_ms",
                       "p50_tick_ms", "p99_tick_ms", "slow_ticks", "interrupted"]


def test_tick_time_percentiles():
    t = FakeTime()
    g = FakeGraph(t, [0.001 * k for k in range(1, 101)])      # 1 .. 100 ms
    stats = run(t, g, ticks=100)
    assert stats.percentile(0) == pytest.approx(0.001)
    assert stats.percentile(50) == pytest.approx(0.050, abs=0.0011)
    assert stats.percentile(99) == pytest.approx(0.099, abs=0.0011)
    assert stats.percentile(100) == pytest.approx(0.1)
    assert stats.percentile(0, skip=90) == pytest.approx(0.091)
    assert f"p50 {stats.percentile(50) * 1e3:.2f} / p99 {stats.percentile(99) * 1e3:.2f} ms" in stats.summary()


def test_tick_history_is_bounded(monkeypatch):
    from flowgraph import loop
    monkeypatch.setattr(loop, "TICK_HISTORY", 8)
    stats = loop.LoopStats()
    for k in range(100):
        stats.record(float(k))
    assert len(stats.tick_times) <= 8 and stats.tick_times[-1] == 99.0


def test_summary_text():
    t = FakeTime()
    g = FakeGraph(t, [0.01, 0.02, 0.03, 0.02, 0.03])
    stats = run(t, g, ticks=5, rate=10.0)
    assert stats.summary() == "5 ticks in 0.430 s, 10.0 Hz (target 10 Hz), worst tick 30.00 ms"


def test_summary_text_with_slow_ticks():
    t = FakeTime()
    g = FakeGraph(t, [0.0, 0.5, 0.0, 0.0])
    stats = run(t, g, ticks=4, rate=10.0)
    assert stats.summary() == "4 ticks in 0.700 s, 5.0 Hz (target 10 Hz), worst tick 500.00 ms, 1 slow"


def test_summary_text_without_rate():
    t = FakeTime()
    g = FakeGraph(t, [0.25, 0.25])
    stats = run(t, g, ticks=2)
    assert stats.summary() == "2 ticks in 0.500 s, 4.0 Hz, worst tick 250.00 ms"


def test_empty_stats():
    s = LoopStats()
    assert s.achieved_rate == 0.0
    assert s.summary() == "0 ticks in 0.000 s, 0.0 Hz, worst tick 0.00 ms"


# --------------------------------------------------------------------------
# Bad arguments
# --------------------------------------------------------------------------

@pytest.mark.parametrize("rate", [0, 0.0, -1.0])
def test_rate_must_be_positive(rate):
    t = FakeTime()
    g = FakeGraph(t)
    with pytest.raises(ValueError, match=r"^rate must be > 0 Hz$"):
        run(t, g, ticks=1, rate=rate)
    assert g.dts == []


def test_ticks_must_not_be_negative():
    t = FakeTime()
    g = FakeGraph(t)
    with pytest.raises(ValueError, match=r"^ticks must be >= 0$"):
        run(t, g, ticks=-1)
    assert g.dts == []


def test_graph_run_passes_arguments_through():
    g = flowgraph.load("flowgraph: 1\nnodes:\n  t: {type: core.timer}\n")
    stats = g.run(ticks=3, dt=0.5)
    assert isinstance(stats, LoopStats)
    assert stats.ticks == 3
    assert g.get("t.elapsed") == 1.5
    with pytest.raises(ValueError, match="rate must be > 0 Hz"):
        g.run(ticks=1, rate=-2)
    g.close()
    assert math.isfinite(stats.elapsed)
