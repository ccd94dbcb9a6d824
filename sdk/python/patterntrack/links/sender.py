"""Authenticated host -> module messages (config, surface, slot schedule, capture plan)."""

from __future__ import annotations

import time
from pathlib import Path

from .. import wire
from .base import Link


class ModuleRejected(RuntimeError):
    """The module answered with an Ack whose code is not OK (.code says why)."""

    def __init__(self, message: str, code: wire.Error) -> None:
        super().__init__(message)
        self.code = code


def next_counter(counter_file: str | Path | None = None) -> int:
    """First counter for a new session: above the last one used (kept in counter_file)
    and at least wall-clock microseconds, so a host restart never reuses a counter."""
    now_us = time.time_ns() // 1000
    last = 0
    if counter_file is not None:
        p = Path(counter_file)
        if p.is_file():
            text = p.read_text().strip()
            last = int(text) if text.isdigit() else 0
    return max(last + 1, now_us)


class AuthenticatedSender:
    """Signs messages for one module with the pairing key and sends them over a link.

    key: the 32-byte key from pairing. counter_file (optional) remembers the last counter
    used so that counters keep rising across host restarts even if the wall clock steps
    back."""

    def __init__(
        self,
        link: Link,
        module_id: int,
        key: bytes,
        counter_file: str | Path | None = None,
    ) -> None:
        if len(key) != 32:
            raise ValueError("pairing key must be 32 bytes")
        self.link = link
        self.module_id = module_id
        self.counter_file = Path(counter_file) if counter_file is not None else None
        self._signer = wire.AuthSigner(bytes(key), next_counter(counter_file))

    def sign(self, payload: wire.Payload) -> tuple[bytes, int]:
        """(message bytes, counter) without sending."""
        counter = self._signer.next_counter
        data = self._signer.encode(self.module_id, payload)
        if self.counter_file is not None:
            self.counter_file.write_text(f"{counter}\n")
        return data, counter

    def send(self, payload: wire.Payload, wait_ack: bool = True, timeout: float = 1.0):
        """Send one signed message; with wait_ack, wait for the module's Ack and raise
        ModuleRejected if it refused (TimeoutError if it did not answer)."""
        if not wire.requires_auth(_type_of(payload)):
            raise ValueError(f"{type(payload).__name__} is not a message that changes the module")
        data, counter = self.sign(payload)
        self.link.send(data, self.module_id)
        if not wait_ack:
            return None
        r = self.link.wait_for(
            lambda m: (
                m.module_id == self.module_id
                and m.type == wire.MsgType.ACK
                and m.payload.ref == counter
            ),
            timeout,
        )
        if r is None:
            raise TimeoutError(f"module {self.module_id:#x} did not acknowledge counter {counter}")
        ack = r.payload
        if ack.code != wire.Error.OK:
            raise ModuleRejected(
                f"module {self.module_id:#x} refused {wire.type_name(ack.acked_type)}: "
                f"{wire.error_name(ack.code)}",
                ack.code,
            )
        return ack


def _type_of(payload: wire.Payload) -> wire.MsgType:
    return {
        wire.Config: wire.MsgType.CONFIG,
        wire.Surface: wire.MsgType.SURFACE,
        wire.SlotSchedule: wire.MsgType.SLOT_SCHEDULE,
        wire.CapturePlan: wire.MsgType.CAPTURE_PLAN,
    }.get(type(payload), wire.MsgType.ACK)
