"""The host's end of one link to its modules: every host tool's way to talk to them.

``ModuleHost`` directs the SDK's pieces for each module it hears on a link: a
``TimeSyncClient`` (requests sent without waiting, answers taken as they arrive, so
dot frames are never held up by an exchange), an ``AuthenticatedSender`` for the
modules whose pairing key it has, and the module's acks and status. ``poll`` hands
out the dot frames; ``host_time_ns`` maps a module timestamp onto the host clock.
A dot frame of a module locked on to free-running emitters keeps its lock label
(``r.payload.lock``, wire version 2) and the module is listed in ``free_running``;
``emission_dots`` (``links/emission.py``) picks one emission's dots and the timing label
for the pose tracker.

With ``receive_thread=True`` a thread of its own takes messages off the link as they
arrive (stamped then by the link) and leaves decoding to ``poll``: while the host is
busy tracking (the tracker releases the GIL) the socket's buffer does not fill, and
time sync answers are stamped when they came, not when the host got round to them.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

from .. import wire
from .base import Link, LinkClosed, Received
from .sender import AuthenticatedSender
from .timesync import TimeSyncClient

RECEIVE_WAKE_S = 0.1  # the receive thread checks this often whether to stop


class ModuleHost:
    """The modules on one link, as the host sees them.

    keys: pairing key per module id (32 bytes): those modules can be sent signed
    messages; counter_files: where each module's last signing counter is kept.
    modules: the ids whose messages are taken (None: any module heard)."""

    def __init__(
        self,
        link: Link,
        keys: dict[int, bytes] | None = None,
        counter_files: dict[int, str | Path] | None = None,
        modules: Iterable[int] | None = None,
        receive_thread: bool = False,
    ) -> None:
        self.link = link
        self.keys = dict(keys or {})
        self.modules = set(modules) if modules is not None else None
        self.clients: dict[int, TimeSyncClient] = {}
        self.senders = {
            mid: AuthenticatedSender(link, mid, k, (counter_files or {}).get(mid))
            for mid, k in self.keys.items()
        }
        self.heard: dict[int, float] = {}  # module id -> host monotonic s it was last heard
        self.acks: list[tuple[int, object]] = []  # (module id, wire.Ack) in arrival order
        self.status: dict[int, object] = {}  # module id -> its last wire.Status
        self.free_running: set[int] = set()  # modules whose dot frames carry a lock label
        self._last_sync: dict[int, float] = {}
        self._received: queue.SimpleQueue[tuple] | None = None  # units from read_units
        self._receiving = False
        self.receiver: threading.Thread | None = None
        if receive_thread:
            self._received = queue.SimpleQueue()
            self._receiving = True
            self.receiver = threading.Thread(target=self._receive, name="link-receive", daemon=True)
            self.receiver.start()

    # -- clocks ---------------------------------------------------------------------------
    def client(self, module_id: int) -> TimeSyncClient:
        if module_id not in self.clients:
            self.clients[module_id] = TimeSyncClient(self.link, module_id)
        return self.clients[module_id]

    def request_time_sync(self, modules: Iterable[int] | None = None) -> None:
        """One time sync request to each module heard (or to `modules`), without waiting."""
        for mid in list(self.heard if modules is None else modules):
            self._last_sync[mid] = time.monotonic()
            try:
                self.client(mid).request()
            except (ValueError, OSError):
                continue  # not reachable right now; the next request may be

    def keep_in_sync(self, period_s: float) -> None:
        """A request to each module heard whose last one is `period_s` old."""
        now = time.monotonic()
        due = [m for m in self.heard if now - self._last_sync.get(m, -1e18) >= period_s]
        if due:
            self.request_time_sync(due)

    def synced(self, module_id: int) -> bool:
        c = self.clients.get(module_id)
        return c is not None and c.estimate.valid

    def host_time_ns(self, module_id: int, module_ns: int) -> int:
        """A module timestamp on the host's monotonic clock (needs synced())."""
        return self.clients[module_id].to_host(module_ns)[0]

    def module_time_ns(self, module_id: int, host_ns: int) -> int:
        """A host monotonic time on the module's clock; unchanged before the first sync."""
        if not self.synced(module_id):
            return host_ns
        return self.clients[module_id].sync.host_to_module(host_ns)[0]

    def frame_time_s(self, r: Received) -> float:
        """Host time (s) of a dot frame's exposure start; its arrival until synced."""
        if self.synced(r.module_id):
            host_ns, _ = self.clients[r.module_id].frame_time(r.payload)
            return host_ns * 1e-9
        return r.host_rx_ns * 1e-9

    # -- host -> module -------------------------------------------------------------------
    def send_signed(self, module_id: int, payload: wire.Payload) -> None:
        """Sign with the module's pairing key and send without waiting; the module's Ack
        arrives in .acks. Raises KeyError without a key, ValueError / OSError when the
        module cannot be reached."""
        self.senders[module_id].send(payload, wait_ack=False)

    # -- module -> host -------------------------------------------------------------------
    def poll(self, timeout: float) -> Iterator[Received]:
        """The dot frames that arrive within `timeout` s (with a receive thread, also
        those already taken off the link by then); time sync answers, acks and status
        are taken in passing."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            r = self._next(left)
            if r is not None and self._take(r):
                yield r
        if self._received is not None:
            for _ in range(self._received.qsize()):
                r = self.link.accept(*self._received.get_nowait())
                if r is not None and self._take(r):
                    yield r

    def _next(self, timeout: float) -> Received | None:
        if self._received is None:
            return self.link.recv(min(RECEIVE_WAKE_S, timeout))
        try:
            unit = self._received.get(timeout=timeout)
        except queue.Empty:
            return None
        return self.link.accept(*unit)

    def _take(self, r: Received) -> bool:
        """Bookkeeping for one message; True for a dot frame to hand out."""
        mid = r.module_id
        if self.modules is not None and mid not in self.modules:
            return False
        self.heard[mid] = time.monotonic()
        if r.type == wire.MsgType.DOT_FRAME:
            if r.payload.lock is not None:
                self.free_running.add(mid)
            return True
        if r.type == wire.MsgType.TIME_SYNC_RESPONSE:
            self.client(mid).answer(r)
        elif r.type == wire.MsgType.ACK:
            self.acks.append((mid, r.payload))
        elif r.type == wire.MsgType.STATUS:
            self.status[mid] = r.payload
        return False

    def _receive(self) -> None:
        assert self._received is not None
        while self._receiving:
            try:
                units = self.link.read_units(RECEIVE_WAKE_S)
            except (LinkClosed, OSError, ValueError):  # closed under the thread
                return
            for unit in units:
                self._received.put(unit)

    def close(self) -> None:
        """Stop the receive thread (if any) and close the link."""
        self._receiving = False
        if self.receiver is not None:
            self.receiver.join()
        self.link.close()
