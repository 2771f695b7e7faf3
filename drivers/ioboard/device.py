"""The I/O board as a rig device: encoder counts → calibrated channels, channel commands → configured outputs."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from drivers.device import (Alarm, ChannelSpec, DeviceHealth, DeviceSample, EventQueue, check_serial_duplex, link_write_losses,
                            stale_limit_s)
from drivers.ioboard import codec
from drivers.ioboard.channels import OUTPUT_KIND, IOBoardChannel, board_channels, exports, link_streams, slots_used
from drivers.ioboard.driver import IOBoard
from drivers.transport import Transport
from rig.errors import ConfigError, DeviceError

RAW_FIELDS = {
    "t_ns": ("integer", "host receive time [ns since run start]"),
    "t_device_ns": ("integer", "board clock, unwrapped [ns]"),
    "seq": ("integer", "frame sequence number"),
    "counts": ("array", "encoder counts, one per board counter"),
    "status": ("integer", "status bits: 1 watchdog, 2 enabled, 4 e-stop, 8 output clamped"),
    "rx_errors": ("integer", "frames the board dropped"),
    "last_command_seq": ("integer", "seq of the last COMMAND the board applied"),
}


STATUS_EVENTS = (
    (codec.STATUS_WATCHDOG, "board_watchdog", "the board's command watchdog tripped: outputs at their safe values",
     "board watchdog cleared by a COMMAND"),
    (codec.STATUS_ESTOP, "estop", "the hardware emergency stop is pressed", "the hardware emergency stop was released"),
)


class IOBoardDevice:
    """An ``IOBoard`` plus the rig channels wired to it; polled once per cycle, or at ``rate_hz``."""

    raw_title = "rig.IOBoardSample"
    raw_fields = RAW_FIELDS

    def __init__(self, name: str, board: IOBoard, channels: Mapping[str, IOBoardChannel], *, rate_hz: float | None,
                 stale_s: float, clock_ns: Callable[[], int], specs: list[ChannelSpec],
                 check_link: Callable[[int], None] | None = None) -> None:
        """``check_link(n_encoders)`` raises ``ConfigError`` when the serial link cannot carry this rig's frames with
        SAMPLEs of the board's ``n_encoders`` counts (``from_rig``: ``channels.link_streams``); None: not checked."""
        self.name = name
        self._check_link = check_link
        self.events = EventQueue()
        self.board = board
        self.transport = board.transport
        self.rate_hz = rate_hz
        self.stale_s = stale_s
        self._clock_ns = clock_ns
        self._period_ns = round(1e9 / rate_hz) if rate_hz else 0
        self._next_request_ns = 0
        self._specs = specs
        self._encoders = [(name, ch) for name, ch in channels.items() if ch.kind == "encoder"]
        self._outputs = [(name, ch) for name, ch in channels.items() if ch.kind != "encoder"]
        self._n_outputs = slots_used(channels.values(), "output")
        self._status = 0  # last status bits seen (events on changes)
        self._safe_raw = [0] * self._n_outputs
        for _, ch in self._outputs:
            for slot in ch.index:
                self._safe_raw[slot] = ch.to_raw(ch.safe_value())

    def exports(self) -> list[ChannelSpec]:
        """Encoder channels (sensors) and output channels (commands) of this board."""
        return self._specs

    @property
    def health(self) -> DeviceHealth:
        """The driver's counters as the runtime's health record, with what the transport dropped of its writes."""
        s, d = self.board.stats, self.board.stats.decoder
        return DeviceHealth(
            samples=s.samples, commands=s.commands, parse_errors=d.length_errors + d.truncated + d.unknown_type + d.payload_errors,
            crc_errors=d.crc_errors, timeouts=s.timeouts, stale=s.stale, out_of_order=s.out_of_order, skipped_bytes=d.skipped_bytes,
            **link_write_losses(self.transport),
        )

    def _output_configs(self, info: codec.Info) -> list[codec.ConfigureOutput]:
        """One CONFIGURE_OUTPUT per board output the rig drives: analog within the board's range, PWM within the channel's."""
        configs = []
        for name, ch in self._outputs:
            kind = OUTPUT_KIND[ch.kind]
            for slot in ch.index:
                if slot >= info.n_outputs:
                    raise DeviceError(f"channels.{name}.index: output {slot} beyond the board's {info.n_outputs} outputs")
                if kind is codec.OutputKind.ANALOG:
                    low, high = info.outputs[slot].analog_min_mv, info.outputs[slot].analog_max_mv
                else:
                    low, high = ch.pulse_min_us, ch.pulse_max_us
                configs.append(codec.ConfigureOutput(index=slot, kind=kind, minimum=low, maximum=high, safe=ch.to_raw(ch.safe_value())))
        return configs

    def open(self) -> None:
        """HELLO/INFO, then check every channel's slot against the board, configure watchdog and outputs.

        HELLO returns the board to its power-up state, so the status bits of an earlier SAMPLE are forgotten: a
        watchdog that tripped while the port was unplugged is no alarm once the handshake has been repeated
        (an e-stop still held shows again in the next SAMPLE).
        """
        info = self.board.open()
        self._status = 0
        for name, ch in self._encoders:
            if ch.index[0] >= info.n_encoders:
                raise DeviceError(f"channels.{name}.index: encoder slot {ch.index[0]} beyond the board's {info.n_encoders} counters")
        if self._check_link is not None:  # the rig file's check counted the counters it reads; every SAMPLE carries all
            try:
                self._check_link(info.n_encoders)
            except ConfigError as exc:
                raise DeviceError(f"the board reports {info.n_encoders} encoder counters, and every SAMPLE carries them all: {exc}") from None
        self.board.configure_outputs(self._output_configs(info))

    def begin_cycle(self) -> None:
        """REQUEST_SAMPLE, once per cycle or when the board's own ``rate_hz`` period has passed."""
        if self._period_ns:
            now = self._clock_ns()
            if now < self._next_request_ns:
                return
            self._next_request_ns = max(self._next_request_ns + self._period_ns, now)
        self.board.request()

    def poll(self) -> list[DeviceSample]:
        """The SAMPLE of this cycle's request if it arrived, calibrated per encoder channel."""
        return [self._sample(reading) for reading in self.board.receive()]

    def _sample(self, reading: Any) -> DeviceSample:
        self._report_status(reading.status)
        counts = reading.counts
        return DeviceSample(
            t_rx_ns=reading.t_host_ns,
            t_device_ns=reading.t_device_ns,
            values={name: ch.counts_to_value(counts[ch.index[0]]) for name, ch in self._encoders},
            raw={
                "t_ns": reading.t_host_ns,
                "t_device_ns": reading.t_device_ns,
                "seq": reading.seq,
                "counts": list(counts),
                "status": reading.status,
                "rx_errors": reading.rx_errors,
                "last_command_seq": reading.last_command_seq,
            },
        )

    def _report_status(self, status: int) -> None:
        """Events for the status bits that came on or went off (watchdog, e-stop; false = healthy)."""
        changed, self._status = status ^ self._status, status
        if not changed:
            return
        for bit, kind, on, off in STATUS_EVENTS:
            if changed & bit:
                self.events.report(*(("warning", kind, on) if status & bit else ("info", kind + "_cleared", off)))

    def awaiting(self) -> bool:
        """The SAMPLE of this cycle's request has not arrived yet."""
        return self.board.pending

    def missed(self) -> None:
        """Give up on this cycle's SAMPLE (a timeout)."""
        self.board.give_up()

    def write(self, commands: Mapping[str, float]) -> None:
        """One COMMAND with every output this board drives (a channel absent from ``commands`` → its safe value)."""
        if not self._n_outputs:
            return
        values = list(self._safe_raw)
        for name, ch in self._outputs:
            if name in commands:
                raw = ch.to_raw(commands[name])
                for slot in ch.index:
                    values[slot] = raw
        self.board.write_outputs(values)

    def alarms(self) -> list[Alarm]:
        """The e-stop and watchdog status bits of the latest SAMPLE, and a restart of the board seen in its clock (its
        encoder counts began again at 0: every angle lost its zero; it holds for the rest of the run)."""
        alarms = [Alarm(kind, on) for bit, kind, on, _ in STATUS_EVENTS if self._status & bit]
        if self.board.restarted is not None:
            before, after = self.board.restarted
            alarms.append(Alarm("device_restarted", f"the board restarted (its clock went from {before / 1e6:.3f} s to {after / 1e6:.3f} s): "
                                                    "its encoder counts began again at 0, so the angles lost their zero"))
        return alarms

    def close(self) -> None:
        """Outputs to their safe values, transport closed."""
        self.board.close()


def from_rig(rig: Any, name: str, transport: Transport, clock_ns: Callable[[], int]) -> IOBoardDevice:
    """The device ``name`` of ``rig`` over ``transport``, stamping receive times with ``clock_ns``."""
    config = rig.devices[name]
    board = IOBoard(transport, config.settings, timeout_s=config.timeout_ms / 1000.0, clock_ns=clock_ns)
    stale_s = stale_limit_s(config.rate_hz, rig.rate_hz, config.timeout_ms, config.stale_ms)
    return IOBoardDevice(name, board, board_channels(rig, name), rate_hz=config.rate_hz, stale_s=stale_s,
                         clock_ns=clock_ns, specs=exports(rig, name),
                         check_link=lambda n_encoders: check_serial_duplex(rig, name, link_streams(rig, name, n_encoders)))
