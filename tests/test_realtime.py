"""The simulator's real-time account: achieved rate, command latency, unanswered ticks, falling behind."""

import math

import pytest
from crowd_sim_node.realtime import RECENT_TICKS, RealtimeStats


def test_a_run_that_keeps_up_is_counted_as_such():
    stats = RealtimeStats(4.0)
    for k in range(40):
        stats.tick(0.25 * k)
        stats.command(0.25 * k + 0.05)
        stats.command(0.25 * k + 0.07)        # a second command answers nothing more
    summary = stats.summary()
    assert summary["achieved_rate_hz"] == pytest.approx(4.0)
    assert summary["latency_p50_s"] == pytest.approx(0.05) and summary["unanswered_ticks"] == 0
    assert not stats.behind()


def test_a_slow_world_is_behind_and_silent_ticks_are_unanswered():
    stats = RealtimeStats(10.0)
    for k in range(RECENT_TICKS + 5):
        stats.tick(0.25 * k)                  # 4 Hz of the 10 wanted
        if k % 2:
            stats.command(0.25 * k + 0.2)
    assert stats.behind() and stats.recent_rate_hz() == pytest.approx(4.0)
    assert stats.summary()["unanswered_ticks"] == (RECENT_TICKS + 5) // 2
    assert "4.00 Hz achieved of 10.00 Hz" in stats.line()


def test_no_commands_give_no_latency():
    stats = RealtimeStats(4.0)
    stats.tick(0.0)
    assert math.isnan(stats.summary()["latency_p50_s"]) and math.isnan(stats.summary()["achieved_rate_hz"])
