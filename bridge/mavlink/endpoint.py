"""MavlinkEndpoint: the bridge's MAVLink face, tying connections, streams, messages, commands,
parameters and the calibration protocol.

The pipeline drives it from one thread (it is not thread-safe):

- ``publish(sample, estimate)`` once per sample sends the sample-driven streams that are due;
- ``tick()`` often (>= 50 Hz) sends the clock-driven streams (HEARTBEAT, SYS_STATUS, the
  MAG_HDG NAMED_VALUE_FLOAT, MAG_CAL_PROGRESS during a compass calibration), paced parameter
  lists and the calibration protocol's timed messages, on the endpoint clock;
- ``poll()`` reads what the ground stations sent, answers it and returns ``EndpointRequest``s;
- ``set_parameters(table)`` says what the parameter protocol serves, ``parameter_applied``
  reports a write the pipeline made (or refused), ``calibration_update`` a calibration
  session's progress.

Which messages exist, what drives them and their default rates is the registry
(``bridge.mavlink.registry``). Streams go to every client (``bridge.mavlink.clients``: a
serial, TCP or udpout output's far end, or each ground station a udpin output heard from
lately), each with its own rates; replies go to the client the request came from. Every
client's packets are rate-limited before they are parsed, and every decoded message passes
``_authorized`` before it is handled; ``stats`` counts what was rejected.

``attach_tlog(writer)`` logs the traffic in a MAVLink tlog: every message the endpoint sends,
once however many connections it went to (the first connection's packet, as MAVProxy logs what
it sends to its master), and every packet received on every connection (but our own looped
back), stamped by the writer.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Hashable
from typing import TYPE_CHECKING, Any

import numpy as np

from bridge.mavlink import commands, ftp, messages, registry, status_messages
from bridge.mavlink.calibration_protocol import CalibrationProtocol
from bridge.mavlink.calibration_run import COMMANDS as CALIBRATION_COMMANDS
from bridge.mavlink.clients import Client
from bridge.mavlink.connection import EndpointError
from bridge.mavlink.endpoint_settings import (
    DEFAULT_ENDPOINT_SETTINGS,
    EndpointSettings,
    keep_fixed,
)
from bridge.mavlink.links import ConnectionStats, EndpointStats, Link, TrafficLog, open_link
from bridge.mavlink.params import ParameterServer
from bridge.mavlink.requests import EndpointRequest, ResetEstimator
from bridge.mavlink.sample_streams import send_sample_streams
from bridge.mavlink.signing_gate import SigningGate
from bridge.mavlink.stream_requests import log_interval_request, request_data_stream
from bridge.mavlink.streams import StreamSchedule
from bridge.parameter_table import ParameterTable
from bridge.records import CalibrationProgress, Estimate, EstimatorFlags, ImuSample, LinkHealth

if TYPE_CHECKING:
    from bridge.tlog import TlogWriter

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_ENDPOINT_SETTINGS",
    "ConnectionStats",
    "EndpointError",
    "EndpointRequest",
    "EndpointSettings",
    "EndpointStats",
    "MavlinkEndpoint",
    "ResetEstimator",
]

MAV_SEVERITY_WARNING = 4
_MISSING = object()
_CHANGE_PLAN = tuple(
    (row.msg_id, row.change_key) for row in registry.SAMPLE_ROWS if row.change_key is not None
)


class MavlinkEndpoint:
    """The bridge's MAVLink endpoint. See the module docstring for how the pipeline drives it.

    ``clock`` returns seconds since bridge start; by default monotonic seconds since this object
    was made. Inject one for deterministic tests.
    """

    def __init__(
        self,
        settings: EndpointSettings = DEFAULT_ENDPOINT_SETTINGS,
        clock: Callable[[], float] | None = None,
    ):
        self._settings = settings
        if clock is None:
            start = time.monotonic()

            def clock() -> float:
                return time.monotonic() - start

        self._clock: Callable[[], float] = clock
        self._links: list[Link] = []
        self._traffic = TrafficLog()
        self._open = False
        self._sample_period_s: float | None = None
        self._text_id = 0
        self._handler_failures = 0
        self._signing: SigningGate | None = None
        """MAVLink 2 signing, while the endpoint is open with a signing key."""
        """Messages a handler failed on (logged with the traceback the first time)."""
        self._state = registry.Published()
        """What the message builders read."""
        self._last_change: list[Hashable] = [_MISSING] * len(_CHANGE_PLAN)
        """Change keys last published (the estimator flags), as ``_CHANGE_PLAN``; a change is
        sent at once."""
        ids = (settings.system_id, settings.component_id)
        self._params = ParameterServer(self, *ids)
        self._calibration = CalibrationProtocol(self, *ids)
        self._state.calibration = self._calibration
        self._handlers: dict[str, Callable[[Client, Any, list[EndpointRequest]], None]] = {
            "COMMAND_LONG": lambda link, m, r: self._command(
                link, commands.from_command_long(m), r
            ),
            "COMMAND_INT": lambda link, m, r: self._command(link, commands.from_command_int(m), r),
            "COMMAND_ACK": lambda link, m, r: r.extend(self._calibration.handle_ack(link, m)),
            "REQUEST_DATA_STREAM": lambda link, m, r: self._request_data_stream(link, m),
            "PING": lambda link, m, r: self._ping(link, m),
            "PARAM_REQUEST_LIST": lambda link, m, r: self._params.handle_request_list(link, m),
            "PARAM_REQUEST_READ": lambda link, m, r: self._params.handle_request_read(link, m),
            "PARAM_SET": lambda link, m, r: r.extend(
                self._params.handle_set(link, m, self._clock())
            ),
            "FILE_TRANSFER_PROTOCOL": lambda link, m, r: self._ftp(link, m),
        }

    @property
    def settings(self) -> EndpointSettings:
        return self._settings

    @property
    def is_open(self) -> bool:
        return self._open

    def open(self) -> None:
        """Open every output; on any failure close the ones already open and raise
        ``EndpointError``. Opening an open endpoint does nothing."""
        if self._open:
            return
        outputs = self._settings.outputs
        if not outputs:
            raise EndpointError(
                "no MAVLink outputs configured: give at least one connection string, "
                "e.g. udpout:127.0.0.1:14550"
            )
        self._signing = SigningGate.from_settings(self._settings)
        seen: set[str] = set()
        for url in outputs:
            if url in seen:
                raise EndpointError(f"MAVLink output {url!r} is listed twice")
            seen.add(url)
        links: list[Link] = []
        try:
            for url in outputs:
                links.append(
                    open_link(
                        url,
                        self._settings,
                        self._new_schedule,
                        self._build_once,
                        self._traffic,
                        self._clock(),
                        self._client_joined,
                    )
                )
        except EndpointError:
            for link in links:
                link.close()
            raise
        self._links = links
        self._open = True

    def close(self) -> None:
        """Close every connection; the stats stay readable. Safe to call twice."""
        if not self._open:
            return
        for link in self._links:
            try:
                link.close()
            except OSError as exc:
                log.warning("closing MAVLink connection %s: %s", link.url, exc)
        self._open = False

    def __enter__(self) -> MavlinkEndpoint:
        self.open()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def attach_tlog(self, writer: TlogWriter | None) -> None:
        """Log every packet sent and received from now on in ``writer`` (None: stop), stamped
        on its clock; its owner closes it. Attach before ``open`` to log the first HEARTBEAT."""
        self._traffic.writer = writer

    def set_sample_rate(self, rate_hz: float) -> None:
        """The device's sample rate (Hz): sample-driven intervals are clamped to >= 1/rate."""
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"sample rate must be a positive number of Hz, got {rate_hz!r}")
        self._sample_period_s = 1.0 / rate_hz
        for client in self._clients():
            client.schedule.set_sample_period(self._sample_period_s)

    def set_health(self, health: LinkHealth) -> None:
        """The device link's health, reported in HEARTBEAT.system_status and SYS_STATUS."""
        self._state.health = health

    def update_settings(self, settings: EndpointSettings) -> None:
        """New settings while running: the default stream rates apply at once on every
        connection (streams a ground station set keep their rate). Outputs and MAVLink ids
        cannot change under a running ground station's feet: a change of those is logged and
        takes effect when the bridge starts again, as do the client limits (``max_clients``,
        ``client_timeout_s``, ``client_messages_per_s``, ``client_message_burst``)."""
        settings = keep_fixed(self._settings, settings)
        self._settings = settings
        rates = settings.default_rates_hz()
        for client in self._clients():
            client.schedule.set_default_rates(rates)

    def set_parameters(self, table: ParameterTable) -> None:
        """The parameters PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET serve; the
        table's values are read when sent. Handing in a new table with the same parameters
        (the pipeline rebuilds it after every change) keeps lists in progress going and
        announces every value that changed with PARAM_VALUE on every connection (a
        calibration's new offsets, say); one with other parameters restarts lists in progress,
        since their count and indices changed."""
        self._params.set_table(table)

    def parameter_applied(self, name: str, accepted: bool, why: str = "") -> None:
        """The pipeline applied a ``SetParameter`` (or refused it, saying ``why``): PARAM_VALUE
        with the table's current value goes to every connection, and a refusal's reason as
        STATUSTEXT to the requester's. Also to announce a value the pipeline changed itself."""
        self._params.applied(name, accepted, why)

    def calibration_update(self, progress: CalibrationProgress) -> None:
        """A calibration session's latest progress: sent as STATUSTEXT prompts, positions,
        MAG_CAL_PROGRESS / MAG_CAL_REPORT and the COMMAND_ACK still owed; HEARTBEAT says
        MAV_STATE_CALIBRATING until it finishes."""
        self._calibration.update(progress, self._clock())

    def publish(
        self,
        sample: ImuSample,
        estimate: Estimate | Callable[[], Estimate],
        flags: EstimatorFlags | None = None,
    ) -> None:
        """Called once per sample: sends each due sample-driven stream, stamped with
        ``sample.time_s``. ``estimate`` may be what builds it, called only if a message needs
        it (at most once), with the estimator's ``flags`` now. Nothing is sent while closed."""
        state = self._state
        state.sample = sample
        state.set_estimate(estimate, flags)
        if sample.mag_ut is not None:
            state.mag_ut = np.array(sample.mag_ut, dtype=float)
            state.mag_seq += 1
        if not self._open:
            return
        self._traffic.new_round()
        changed: tuple[int, ...] = ()
        last_change = self._last_change
        for index, (change_id, change_key) in enumerate(_CHANGE_PLAN):
            key = change_key(state)
            if last_change[index] != key:
                last_change[index] = key
                changed = (*changed, change_id)
        now_s = sample.time_s
        built: dict[tuple[int, ...], Any] = {}
        one_datagram = self._settings.one_datagram_per_sample
        for link in self._clients():
            due = link.schedule.due_ids(now_s, sample_driven=True)
            if due or changed:  # most samples: nothing due on this client
                send_sample_streams(link, due, changed, state, now_s, built, one_datagram)

    def tick(self) -> None:
        """Sends the clock-driven streams that are due, the paced parameter lists and the
        calibration protocol's timed messages, on the endpoint clock."""
        if not self._open:
            return
        self._traffic.new_round()
        now_s = self._clock()
        state = self._state
        built: dict[int, Any] = {}
        clients = self._clients()
        for msg_id, active in registry.GATED_CLOCK_STREAMS:
            dormant = not active(state)
            for client in clients:
                client.schedule.set_dormant(msg_id, dormant)
        for client in clients:
            due = client.schedule.due_ids(now_s, sample_driven=False)
            if not due:
                continue
            for row in registry.CLOCK_ROWS:
                if row.msg_id not in due:
                    continue
                msg = built.get(row.msg_id, _MISSING)
                if msg is _MISSING:
                    msg = built[row.msg_id] = row.build(state, now_s, False)
                if msg is not None:
                    client.send(msg)
        self._params.pump(now_s, clients)
        self._calibration.tick(now_s)
        if self._traffic.writer is not None:
            self._traffic.writer.flush_if_due()

    def poll(self) -> list[EndpointRequest]:
        """Reads and answers what waits on every output, without blocking, at most
        ``links.MAX_DATAGRAMS_PER_RECEIVE`` packets per output (the rest waits for the next
        call); forgets udpin clients that fell silent; returns what the pipeline has to do."""
        requests: list[EndpointRequest] = []
        if not self._open:
            return requests
        self._traffic.new_round()
        now_s = self._clock()
        for link in self._links:
            received = link.receive(now_s, self._authorized)
            for gone in received.forgotten:
                self._params.forget(gone)
            for client, msg in received.messages:
                handler = self._handlers.get(msg.get_type())
                if handler is None:
                    continue
                try:
                    handler(client, msg, requests)
                except Exception:  # a packet nobody foresaw must not stop the bridge
                    link.refused += 1
                    self._handler_failures += 1
                    report = log.exception if self._handler_failures == 1 else log.debug
                    report("MAVLink %s from %s could not be handled", msg, client.name)
        requests.extend(self._calibration.due_requests(self._clock()))
        return requests

    def statustext(self, severity: int, text: str) -> None:
        """Send ``text`` with MAV_SEVERITY ``severity`` to every connection; texts over 50 bytes
        go out as chunks sharing one id (MAVLink 2 id/chunk_seq). A severity outside 0..7 (it
        may come from the device) is clamped rather than refused."""
        self.text(severity, text)

    @property
    def estimator_resets(self) -> int:
        """Estimator resets requested through this endpoint (ODOMETRY.reset_counter mod 256)."""
        return self._state.estimator_resets

    @property
    def stats(self) -> EndpointStats:
        signing = None if self._signing is None else self._signing.stats
        return EndpointStats(tuple(link.stats() for link in self._links), signing)

    @property
    def signing(self) -> bool:
        """Whether the endpoint is open with MAVLink 2 signing on."""
        return self._signing is not None

    # links.Outbox, for the parameter and calibration protocols

    def send(self, link: Client | None, msg: Any) -> None:
        """``msg`` to client ``link``, or to every client when ``link`` is None."""
        if not self._open:
            return
        if link is None:
            self._traffic.new_round()
        for target in self._clients() if link is None else (link,):
            target.send(msg)

    def text(self, severity: int, text: str, link: Client | None = None) -> None:
        """STATUSTEXT ``text`` to client ``link``, or to every client when ``link`` is None."""
        severity = min(max(int(severity), 0), 7)
        text_id = 0
        if len(status_messages.split_statustext(text)) > 1:
            self._text_id = self._text_id % messages.UINT16_MAX + 1
            text_id = self._text_id
        chunks = status_messages.statustext(severity, text, text_id)
        if not self._open:
            log.debug("endpoint closed, STATUSTEXT not sent: %s", text)
            return
        for chunk in chunks:
            self.send(link, chunk)

    # internals

    def quiet_until_s(self, sample_driven: bool = True) -> float:
        """Earliest end of a client's quiet window of that group (``StreamSchedule``); +inf
        with no client or while closed, -inf when one is not known."""
        clients = self._clients() if self._open else ()
        return min((c.schedule.quiet_until_s(sample_driven) for c in clients), default=math.inf)

    def _clients(self) -> list[Client]:
        """Every client of every output, in output order."""
        return [client for link in self._links for client in link.clients]

    def _new_schedule(self) -> StreamSchedule:
        """A new client's stream schedule: the configured defaults."""
        s = self._settings
        return StreamSchedule(
            s.default_rates_hz(),
            self._sample_period_s,
            min_clock_interval_s=1.0 / s.clock_stream_max_hz,
        )

    def _client_joined(self, client: Client) -> None:
        """A new client (a udpin sender's first valid packet, or an output's far end), before
        its first packet is parsed with ``client.mav``: set up for signing when it is on."""
        if self._signing is not None:
            self._signing.join(client)

    def _authorized(self, client: Client, msg: Any) -> bool:
        """Whether ``msg`` from ``client`` may be handled; every decoded message passes here
        before any handler. With signing on, ``SigningGate.check`` decides, and a refusal is
        counted (``stats.signing``, ``packets_rejected``) and told to the client once per kind
        of message, never packet by packet (a flood of unsigned commands gets no flood of
        answers); telemetry still flows to ground stations without the key."""
        if self._signing is None:
            return True
        allowed, tell = self._signing.check(client, msg)
        if tell is not None:
            self.text(MAV_SEVERITY_WARNING, tell, client)
        return allowed

    def _for_us(self, target_system: int, target_component: int) -> bool:
        return commands.addressed_to_us(
            target_system, target_component, self._settings.system_id, self._settings.component_id
        )

    def _build_once(self, link: Client, msg_id: int) -> tuple[int, Any | None]:
        """A one-shot message for REQUEST_MESSAGE, with the MAV_RESULT to acknowledge."""
        row = registry.BY_ID.get(msg_id)
        if row is None:
            return commands.MAV_RESULT_DENIED, None
        state = self._state
        mag_updated = False
        if row.mag_flagged and state.sample is not None and state.estimate is not None:
            mag_updated = link.highres_mag_seq != state.mag_seq
            link.highres_mag_seq = state.mag_seq
        return row.answer_request(state, self._clock(), mag_updated)

    def _command(
        self, link: Client, cmd: commands.Command, requests: list[EndpointRequest]
    ) -> None:
        if not self._for_us(cmd.target_system, cmd.target_component):
            return
        sender = (cmd.source_system, cmd.source_component)
        if cmd.command in CALIBRATION_COMMANDS:
            outcome = self._calibration.handle_command(link, cmd, self._clock())
            link.send(status_messages.command_ack(cmd.command, outcome.result, *sender))
            for severity, text in outcome.texts:
                self.text(severity, text, link)
            requests.extend(outcome.requests)
            return
        result = commands.handle_command(cmd, link, self._settings.component_id)
        if (
            cmd.command == commands.MAV_CMD_SET_MESSAGE_INTERVAL
            and result.result == commands.MAV_RESULT_ACCEPTED
        ):
            log_interval_request(link, int(cmd.params[0]), cmd.params[1])
        link.send(status_messages.command_ack(cmd.command, result.result, *sender))
        for reply in result.replies:
            link.send(reply)
        if result.reset_estimator:
            # Counted here, where the reset is decided: the pipeline acts on the request before
            # the next publish, so every ODOMETRY after it carries the new count.
            self._state.estimator_resets += 1
            requests.append(ResetEstimator(*sender, link.url))

    def _request_data_stream(self, link: Client, msg: Any) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        request_data_stream(link, msg, self._settings.accept_request_data_stream)

    def _ping(self, link: Client, msg: Any) -> None:
        # A request has targets 0; a PING with targets is someone's response: not for us.
        if msg.target_system == 0 and msg.target_component == 0:
            sender = (msg.get_srcSystem(), msg.get_srcComponent())
            link.send(status_messages.ping_reply(msg.time_usec, msg.seq, *sender))

    def _ftp(self, link: Client, msg: Any) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        answer = ftp.reply(msg)
        if answer is not None:
            link.send(answer)
