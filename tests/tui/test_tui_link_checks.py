"""The link checks on their own, with exact inputs: packet loss from sequence numbers, restarts
and interleaved clocks from time_boot_ms, the link state and the stream-rate conversions."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import all as dialect

from tui.event_log import EventLog
from tui.heartbeat import HeartbeatWatch
from tui.link_restart import RestartWatch
from tui.packet_loss import PacketLoss
from tui.settings import ClientSettings
from tui.stream_rates import (
    interval_param_us,
    message_id,
    message_name,
    rate_from_interval_us,
)
from tui.telemetry import Telemetry

SOURCE = (1, 1)


def feed(loss: PacketLoss, seqs: list[int], start_s: float = 0.0, period_s: float = 0.01) -> None:
    for k, seq in enumerate(seqs):
        loss.add("bridge", seq, start_s + k * period_s)


def test_packet_loss_counts_the_gaps_across_the_wrap():
    loss = PacketLoss(window_s=100.0, resync_gap_s=1.0)
    sent = list(range(601))  # wraps twice; the last one arrives
    kept = [n % 256 for n in sent if n % 10 != 9]  # every 10th lost
    feed(loss, kept)
    received, lost = loss.counts(now_s=10.0)
    assert (received, lost) == (len(kept), 60)
    assert loss.loss_pct(now_s=10.0) == pytest.approx(100 * 60 / 601)


def test_packet_loss_forgives_late_packets_and_resyncs_after_a_silence():
    loss = PacketLoss(window_s=100.0, resync_gap_s=1.0)
    feed(loss, [0, 1, 2, 4, 3, 5, 6])  # 3 arrives late: not lost after all
    assert loss.counts(now_s=1.0) == (7, 0)
    # After a 5 s silence the counter starts anywhere: no loss is counted for the jump.
    loss.add("bridge", 200, 6.0)
    loss.add("bridge", 201, 6.01)
    assert loss.counts(now_s=7.0) == (9, 0)


def test_packet_loss_needs_enough_packets_and_forgets_the_old_window():
    loss = PacketLoss(window_s=1.0, resync_gap_s=1.0, min_packets=10)
    feed(loss, [0, 2, 4])  # 2 lost of 5 sent: too few to say
    assert loss.loss_pct(now_s=0.05) is None
    feed(loss, [5 + k for k in range(100)], start_s=0.05)
    assert loss.loss_pct(now_s=1.0) == pytest.approx(100 * 2 / 105)
    assert loss.loss_pct(now_s=2.5) is None  # the window moved past them all


def test_two_counters_on_one_key_are_called_interleaved():
    loss = PacketLoss(window_s=100.0, resync_gap_s=1.0)
    a, b = list(range(0, 50)), list(range(100, 150))
    feed(loss, [seq for pair in zip(a, b, strict=True) for seq in pair])
    assert loss.interleaved(now_s=2.0) == ["bridge"]
    single = PacketLoss(window_s=100.0, resync_gap_s=1.0)
    feed(single, [n for n in range(100) if n % 7])
    assert single.interleaved(now_s=2.0) == []


def test_a_clock_going_back_is_a_restart_once_the_old_clock_stays_away():
    watch = RestartWatch(tolerance_ms=250, confirm_s=1.0, hold_s=5.0)
    for k in range(100):
        watch.seen(SOURCE, "ATTITUDE", 5000 + 20 * k, now_s=k * 0.02)
    watch.seen(SOURCE, "ATTITUDE", 6950, now_s=2.0)  # 30 ms back: reordered, not a restart
    watch.seen(SOURCE, "ATTITUDE", 40, now_s=3.0)
    watch.seen(SOURCE, "ATTITUDE", 60, now_s=3.02)
    assert watch.due(now_s=3.5) == []  # not yet confirmed
    [restart] = watch.due(now_s=4.0)
    assert (restart.source, restart.kind, restart.old_ms, restart.new_ms) == (
        SOURCE,
        "ATTITUDE",
        6980,
        40,
    )
    assert "went back from 7.0 s to 0.0 s" in restart.describe()
    assert watch.due(now_s=10.0) == []
    assert watch.interleaving(now_s=10.0) == []


def test_two_interleaved_clocks_are_not_a_restart():
    watch = RestartWatch(tolerance_ms=250, confirm_s=1.0, hold_s=5.0)
    for k in range(50):
        now = k * 0.02
        watch.seen(SOURCE, "ATTITUDE", 9000 + 20 * k, now)  # one bridge
        watch.seen(SOURCE, "ATTITUDE", 1000 + 20 * k, now + 0.01)  # another, started later
    assert watch.interleaving(now_s=1.0) == [SOURCE]
    assert watch.due(now_s=3.0) == []


def test_link_state_waiting_connected_lost_and_back():
    watch = HeartbeatWatch(timeout_s=3.0, log=EventLog(10), start_s=100.0)
    heartbeat = dialect.MAVLink_heartbeat_message(0, 0, 0, 0, 4, 3)
    assert watch.state(now_s=104.0) == ("waiting", 4.0)
    watch.seen(heartbeat, SOURCE, now_s=105.0)
    watch.seen(heartbeat, SOURCE, now_s=106.0)
    assert watch.state(now_s=107.0) == ("connected", 2.0)
    assert watch.state(now_s=119.0) == ("lost", 10.0)  # overdue since 106 + 3
    watch.seen(heartbeat, SOURCE, now_s=120.0)
    assert watch.state(now_s=120.5) == ("connected", 0.5)


def attitude(sender: dialect.MAVLink, time_boot_ms: int) -> object:
    msg = dialect.MAVLink_attitude_message(time_boot_ms, 0, 0, 0, 0, 0, 0)
    msg.pack(sender)  # gives it a header with the sender's next sequence number
    sender.seq = (sender.seq + 1) % 256
    return msg


def test_a_restart_resets_the_rates_and_ages_keep_counting():
    log = EventLog(50)
    telemetry = Telemetry(ClientSettings(rate_window_s=3.0, restart_confirm_s=1.0), log)
    old, new = (dialect.MAVLink(None, srcSystem=1, srcComponent=1) for _ in range(2))
    for k in range(101):  # 2 s at 50 Hz, bridge clock 10.00 .. 12.00 s
        telemetry.record(attitude(old, 10_000 + 20 * k), SOURCE, now_s=k * 0.02)
        telemetry.check(k * 0.02)
    # 2 s of silence, then the restarted bridge at 50 Hz from 0 ms (noticed at t = 5.0 s).
    t = 4.0
    for k in range(56):
        t = 4.0 + 0.02 * k
        telemetry.record(attitude(new, 20 * k), SOURCE, now_s=t)
        telemetry.check(t)
    snap = telemetry.snapshot("url", True, now_s=t)
    assert snap.restarts == 1
    assert snap.restart_age_s is not None and 0.0 <= snap.restart_age_s <= 0.1 + 1e-9
    assert any("restarted" in e.text for e in log.since(0))
    # Only arrivals since the restart count: 50 Hz, not the mix of both runs and the gap.
    assert snap.rates_hz["ATTITUDE"] == pytest.approx(50.0, rel=1e-6)
    assert snap.message_age_s["ATTITUDE"] == pytest.approx(0.0)
    later = telemetry.snapshot("url", True, now_s=t + 7.5)
    assert later.message_age_s["ATTITUDE"] == pytest.approx(7.5)
    assert not later.is_fresh("ATTITUDE", max_age_s=1.0)


def test_stream_rate_conversions():
    assert message_id("attitude") == dialect.MAVLINK_MSG_ID_ATTITUDE
    assert message_id(105) == 105
    assert message_name(dialect.MAVLINK_MSG_ID_HIGHRES_IMU) == "HIGHRES_IMU"
    assert interval_param_us(20.0) == 50_000
    assert interval_param_us(0.0) == -1
    assert interval_param_us(None) == 0
    assert rate_from_interval_us(20_000) == pytest.approx(50.0)
    assert rate_from_interval_us(-1) == 0.0
    assert rate_from_interval_us(0) is None
    with pytest.raises(ValueError, match="unknown MAVLink message"):
        message_id("NOT_A_MESSAGE")
    with pytest.raises(ValueError, match="finite number of Hz"):
        interval_param_us(-2.0)
