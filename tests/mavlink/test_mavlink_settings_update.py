"""New endpoint settings while running: the stream-rate parameters (SR_*_HZ) apply at once."""

from __future__ import annotations

import dataclasses
import logging

from mavlink_testkit import of_type, publish_run

from bridge.mavlink.streams import MSG_ATTITUDE


def one_second(endpoint, peer, start_s: float, marker: str) -> list:
    publish_run(endpoint, start_s, 200, peer)
    endpoint.statustext(6, marker)
    return peer.collect_until_marker(marker)


def test_new_default_rates_apply_at_once_but_not_over_a_ground_stations_choice(linked):
    endpoint, peer = linked
    peer.conn.mav.command_long_send(1, 1, 511, 0, MSG_ATTITUDE, 100_000, 0, 0, 0, 0, 0)  # 10 Hz
    peer.wait_type("COMMAND_ACK", pump=endpoint.poll)
    settings = dataclasses.replace(endpoint.settings, imu_rate_hz=20.0, attitude_rate_hz=25.0)
    endpoint.update_settings(settings)
    msgs = one_second(endpoint, peer, 0.0, "after")
    assert len(of_type(msgs, "RAW_IMU")) == 20  # was 50: at its default, so it follows
    assert len(of_type(msgs, "ATTITUDE")) == 10  # the ground station's 10 Hz stays
    assert len(of_type(msgs, "ATTITUDE_QUATERNION")) == 25
    peer.conn.mav.command_long_send(1, 1, 511, 0, MSG_ATTITUDE, 0, 0, 0, 0, 0, 0)  # default
    peer.wait_type("COMMAND_ACK", pump=endpoint.poll)
    assert len(of_type(one_second(endpoint, peer, 5.0, "default"), "ATTITUDE")) == 25


def test_outputs_and_ids_wait_for_the_next_start(linked, caplog):
    endpoint, peer = linked
    before = endpoint.settings
    with caplog.at_level(logging.WARNING):
        endpoint.update_settings(dataclasses.replace(before, system_id=9, imu_rate_hz=10.0))
    assert "next start" in caplog.text
    assert (endpoint.settings.system_id, endpoint.settings.imu_rate_hz) == (1, 10.0)
    msgs = one_second(endpoint, peer, 0.0, "after")
    assert {m.get_srcSystem() for m in msgs} == {1}
    assert len(of_type(msgs, "RAW_IMU")) == 10
