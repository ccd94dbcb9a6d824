"""The demo's host: the SDK's host path (patterntrack.links.ModuleHost) over one UDP
socket on loopback, which every module sends to, and the slot schedule it sends them."""

from __future__ import annotations


class Host:
    """The modules' UDP links: a ``links.UdpLink`` read by a ``links.ModuleHost`` with
    a receive thread (time sync clients, signed senders, acks), as `patterntrack track`
    reads its modules."""

    def __init__(self, n: int, keys: dict[int, bytes], receive_buffer: int | None = None):
        from patterntrack import links

        if receive_buffer is None:  # the package's setting, read when a host is made
            from . import HOST_RCVBUF_BYTES as receive_buffer
        self.n = n
        self.link = links.UdpLink("127.0.0.1", 0, accept_any=True, receive_buffer=receive_buffer)
        self.modules = links.ModuleHost(self.link, keys, receive_thread=True)
        self.port = self.link.address[1]
        self.receive_buffer = self.link.receive_buffer  # bytes the kernel granted

    @property
    def receiver(self):
        return self.modules.receiver

    @property
    def socket_drops(self) -> int:
        """Datagrams the socket dropped while its buffer was full (Linux)."""
        return self.link.stats["socket_drops"]

    @property
    def decode_errors(self) -> int:
        return self.link.stats["decode_errors"]

    @property
    def addr(self) -> dict[int, tuple]:
        """Module id -> the UDP address it sends from (and answers go to)."""
        return {mid: self.link.module_address(mid) for mid in self.modules.heard}

    @property
    def acks(self) -> list:
        """(module id, wire.Ack) in arrival order."""
        return self.modules.acks

    def close(self) -> None:
        self.modules.close()

    def forget_modules(self) -> None:
        """New module processes will send from new ports."""
        self.link.forget_modules()
        self.modules.heard.clear()

    def request_time_sync(self) -> None:
        self.modules.request_time_sync()

    def synced(self, mid: int) -> bool:
        return self.modules.synced(mid)

    def to_host_ns(self, mid: int, module_ns: int) -> int:
        return self.modules.host_time_ns(mid, module_ns)

    def send_schedule(self, schedule, superframe_start_host_ns: int, only=None) -> None:
        """The slot-schedule message to every module (authenticated), its times
        converted to the module's clock. capture_slot names the first peer's slot;
        slot_owner tells the module every other slot it captures in."""
        from patterntrack import wire

        owners = [0] * schedule.n_slots
        for dev, slot in schedule.assignment.items():
            owners[slot] = dev
        for mid in list(only if only is not None else self.modules.heard):
            msg = wire.SlotSchedule()
            msg.slot_owner = owners
            msg.slot_duration_ns = round(schedule.slot_s * 1e9)
            peers = [s for s in range(schedule.n_slots) if owners[s] not in (0, mid)]
            msg.capture_slot = peers[0] if peers else 0
            msg.superframe_start_ns = int(
                self.modules.module_time_ns(mid, superframe_start_host_ns)
            )
            try:
                self.modules.send_signed(mid, msg)
            except (ValueError, OSError):
                continue  # not heard on this socket (yet): it gets the schedule when it is

    def poll(self, timeout_s: float):
        """Yield (module id, dot frame, host receive ns) for the dot frames that
        arrive within timeout_s, then for those already received by then; time sync
        answers and acks are handled on the way."""
        for r in self.modules.poll(timeout_s):
            yield r.module_id, r.payload, r.host_rx_ns
