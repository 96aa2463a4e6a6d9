"""The endpoint's MAVLink 2 signing policy: each client's pymavlink object set up to sign and
check, and every received message that needs a signature let in only with a good one.

``bridge.mavlink.signing`` holds the key file, the signature check and which messages need a
signature; this module applies them to the endpoint's clients and keeps the books.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

from bridge.mavlink.connection import EndpointError
from bridge.mavlink.endpoint_settings import EndpointSettings
from bridge.mavlink.signing import (
    SignedMavlink,
    SigningKey,
    SigningKeyError,
    SigningStats,
    carries_signature,
    load_signing_key,
    needs_signature,
)

log = logging.getLogger(__name__)

TOLD_PER_CLIENT = 16
"""(client, message type) pairs remembered per allowed client as already told of a refusal;
beyond that the memory is cleared (so clients long gone may be told again)."""


class SigningGate:
    """Signing on the endpoint's clients with ``key``; ``max_clients`` bounds its memory."""

    def __init__(self, key: SigningKey, max_clients: int) -> None:
        self.key = key
        self._stats = SigningStats()
        self._next_link_id = 0
        self._told: set[tuple[str, Any, str]] = set()
        self._told_limit = TOLD_PER_CLIENT * max_clients

    @classmethod
    def from_settings(cls, settings: EndpointSettings) -> SigningGate | None:
        """The gate for ``settings.signing_key_file`` (None: signing off); ``EndpointError``
        saying why when the key file cannot be used."""
        if not settings.signing_key_file:
            return None
        try:
            key = load_signing_key(settings.signing_key_file)
        except SigningKeyError as exc:
            raise EndpointError(f"MAVLink signing: {exc}") from None
        return cls(key, settings.max_clients)

    @property
    def stats(self) -> SigningStats:
        """A copy of the counters."""
        return dataclasses.replace(self._stats)

    def join(self, client: Any) -> None:
        """Set up a new client's pymavlink object (``client.mav``) to sign what it sends and
        check what it receives, with a link id of its own so the signed streams stay apart."""
        mav = client.mav
        if not isinstance(mav, SignedMavlink):
            raise TypeError(f"client {client.name} has no signing-capable MAVLink object")
        mav.enable_signing(self.key, link_id=self._next_link_id)
        self._next_link_id = (self._next_link_id + 1) % 256

    def check(self, client: Any, msg: Any) -> tuple[bool, str | None]:
        """(allowed, what to tell): a message in ``signing.REQUIRES_SIGNATURE`` needs a good
        signature; everything else is allowed. A refusal is counted, and comes with the text to
        tell the client the first time that client sends that kind (None after that)."""
        if not needs_signature(msg):
            return True, None
        if msg.get_signed():
            self._stats.signed += 1
            return True, None
        badly_signed = carries_signature(msg)
        if badly_signed:
            self._stats.badly_signed_refused += 1
        else:
            self._stats.unsigned_refused += 1
        # By address, not by Client object: a sender that is not a client yet (its unsigned
        # commands never make it one) comes as a new Client with every datagram.
        told = (client.url, client.address, msg.get_type())
        if told in self._told:
            return False, None
        if len(self._told) >= self._told_limit:
            self._told.clear()
        self._told.add(told)
        what = (
            f"{msg.get_type()} with a bad signature"
            if badly_signed
            else f"unsigned {msg.get_type()}"
        )
        log.warning(
            "refusing %s from MAVLink client %s: signing is on (counted in stats)",
            what,
            client.name,
        )
        return False, f"Refused {what}: signing is on"
