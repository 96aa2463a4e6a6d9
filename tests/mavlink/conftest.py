"""Fixtures for the endpoint tests: peers and endpoints that are closed after each test."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest
from clients_testkit import Station
from mavlink_testkit import ManualClock, Peer, connect, make_endpoint

from bridge.mavlink import MavlinkEndpoint


@pytest.fixture
def peers() -> Iterator[Callable[[], Peer]]:
    """Make ground-station peers; all are closed at the end of the test."""
    made: list[Peer] = []

    def make() -> Peer:
        peer = Peer()
        made.append(peer)
        return peer

    yield make
    for peer in made:
        peer.close()


@pytest.fixture
def endpoints() -> Iterator[Callable[..., MavlinkEndpoint]]:
    """Make open endpoints (``make_endpoint`` arguments); all are closed at the end."""
    made: list[MavlinkEndpoint] = []

    def make(*outputs: str, **kwargs: Any) -> MavlinkEndpoint:
        endpoint = make_endpoint(*outputs, **kwargs)
        made.append(endpoint)
        return endpoint

    yield make
    for endpoint in made:
        endpoint.close()


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()


@pytest.fixture
def linked(peers, endpoints, clock) -> tuple[MavlinkEndpoint, Peer]:
    """An endpoint (manual clock, 200 Hz device) sending to one peer that knows its address."""
    peer = peers()
    endpoint = endpoints(peer.bridge_output, clock=clock)
    endpoint.set_sample_rate(200.0)
    connect(peer, endpoint)
    return endpoint, peer


@pytest.fixture
def station(linked, clock):
    """A ground station and a healthy endpoint (see ``calibration_testkit.Station``)."""
    from calibration_testkit import HEALTHY, Station

    endpoint, peer = linked
    endpoint.set_health(HEALTHY)
    return Station(endpoint, peer, clock)


@pytest.fixture
def stations() -> Iterator[Callable[..., Station]]:
    """Make ground stations sending to a udpin port; all are closed at the end."""
    made: list[Station] = []

    def make(port: int, **kwargs: Any) -> Station:
        station = Station(port, **kwargs)
        made.append(station)
        return station

    yield make
    for station in made:
        station.close()
