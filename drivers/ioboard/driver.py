"""Host driver of the I/O board (protocol v2): non-blocking request/response over any transport.

``request()`` sends REQUEST_SAMPLE and returns at once; ``receive()`` decodes
whatever arrived and returns the SAMPLE answering the outstanding request (a
SAMPLE answering an older request arrived too late: counted ``stale`` and
dropped; one answering no request we sent: ``out_of_order``). The session
gives up on a reply with ``give_up()`` (a timeout). ``open()`` is the one
blocking exchange: HELLO → INFO, CONFIGURE (watchdog) → ACK; then
``configure_outputs`` sends one CONFIGURE_OUTPUT → ACK per output the rig uses. HELLO is sent again every
``HELLO_RETRY_S`` until INFO comes or ``boot_ms`` has passed: opening a serial port raises DTR, which resets an
Arduino Mega, and its bootloader swallows what arrives for about a second. Board timestamps (µs, 32-bit)
are unwrapped to nanoseconds and kept beside the host receive time. A board clock that steps back, or forward
by ``RESTART_JUMP_S`` more than the host's clock did, belongs to a board that restarted (``restarted``: its
encoder counts began again at 0) — its clock only ever counts up, and a wrap steps forward by little.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

from drivers.ioboard import codec
from drivers.transport import Transport
from rig.errors import DeviceError, NoReplyError

OPEN_TIMEOUT_S = 1.0  # handshake replies may take longer than a cycle's reply timeout (board boot, first exchange)
HELLO_RETRY_S = 0.25  # open(): HELLO again this often until INFO (a board still in its bootloader swallowed it)
SEQ_WINDOW = 0x8000  # a reply within this many seqs behind the outstanding request is late, not foreign
ACK_REASONS = {codec.ACK_BAD_VALUE: "bad value", codec.ACK_UNKNOWN_TYPE: "unknown message type", codec.ACK_BUSY: "busy (outputs enabled)"}
RESTART_JUMP_S = 60.0  # the board's clock ahead of the host's by more than this since the last SAMPLE: a restart
_REQUEST_SAMPLE = codec.RequestSample()  # it has no fields (its seq goes to encode): one serves every request


@dataclass(frozen=True)
class IOBoardSettings:
    """The ioboard's own rig-file keys (``[devices.NAME]``)."""

    watchdog_ms: int = field(default=100, metadata={"min": 10, "max": 60000, "doc": "board command watchdog [ms]"})
    boot_ms: float = field(default=2500.0, metadata={"gt": 0.0, "max": 60000.0,
                           "doc": "open(): how long the board may take to answer HELLO after the port opens (an Arduino Mega resets "
                                  "on the DTR of the open and its bootloader runs ~1 s) [ms]"})
    emulated_reset_ms: float = field(default=0.0, metadata={"min": 0.0, "max": 60000.0,
                                     "doc": "simulation only: the emulated board restarts when its port comes back after an unplug fault "
                                            "(an Arduino Mega resets on the DTR of the open), mute this long (its bootloader), then "
                                            "in its power-up state, its clock and encoder counts from 0; 0 = a board that stays powered [ms]"})
    emulated_clock_ppm: float = field(default=0.0, metadata={"min": -10000.0, "max": 10000.0,
                                      "doc": "simulation only: the emulated board's crystal error [ppm]"})
    emulator: Literal["python", "firmware"] = field(
        default="python", metadata={"doc": "what serves the board in lockstep/emulated runs: drivers/ioboard/emulator.py, or the C firmware (make firmware)"})


class BoardReading(NamedTuple):
    """One SAMPLE as the host saw it; times in ns (host: the run's clock). A named tuple: immutable like a frozen
    dataclass, built in a third of its time (one a cycle)."""

    seq: int
    t_host_ns: int
    t_device_ns: int
    counts: tuple[int, ...]
    status: int
    last_command_seq: int
    rx_errors: int


@dataclass
class DriverStats:
    """Host-side counters (decoder errors are in ``decoder``)."""

    samples: int = 0
    timeouts: int = 0
    stale: int = 0
    out_of_order: int = 0
    commands: int = 0
    decoder: codec.DecoderStats = field(default_factory=codec.DecoderStats)


class IOBoard:
    """Driver of one I/O board behind ``transport``; ``clock_ns`` stamps receive times."""

    def __init__(
        self,
        transport: Transport,
        settings: IOBoardSettings,
        *,
        timeout_s: float = 0.05,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.transport = transport
        self._settings = settings
        self._timeout_s = timeout_s
        self._clock_ns = clock_ns
        self._decoder = codec.FrameDecoder(codec.BOARD_MESSAGES)
        self._seq = 0
        self._pending: int | None = None
        self._last: tuple[int, int] | None = None  # (t_us, host ns) of the last SAMPLE
        self._wraps = 0
        self.restarted: tuple[int, int] | None = None  # (t_us before, t_us after) of the first restart the clock showed
        self.info: codec.Info | None = None
        self.stats = DriverStats(decoder=self._decoder.stats)

    def _send(self, message: codec.Message) -> int:
        self._seq = (self._seq + 1) & 0xFFFF
        self.transport.write(codec.encode(message, self._seq))
        return self._seq

    def _await(self, kind: type[codec.Message], seqs: set[int], wait_s: float | None = None, *, count: bool = True) -> codec.Message | None:
        """Blocking wait for the reply ``kind`` to any of ``seqs`` (handshake only), up to ``wait_s`` [s] (default
        ``OPEN_TIMEOUT_S``, at least the reply timeout); None if none came (a timeout, counted if ``count``)."""
        deadline = time.monotonic() + (max(self._timeout_s, OPEN_TIMEOUT_S) if wait_s is None else wait_s)
        while True:
            while (event := self._decoder.next_event()) is not None:
                if isinstance(event, kind) and event.seq in seqs:
                    return event
            now = time.monotonic()
            if now >= deadline:
                self.stats.timeouts += count
                return None
            self._decoder.receive_data(self.transport.read(deadline - now))

    def open(self) -> codec.Info:
        """Handshake: HELLO → INFO (HELLO repeated until the board answers, up to ``boot_ms``), then CONFIGURE the
        watchdog (raises ``DeviceError`` on failure)."""
        deadline = time.monotonic() + self._settings.boot_ms / 1000.0
        sent: set[int] = set()
        info = None
        while info is None and (left := deadline - time.monotonic()) > 0:
            sent.add(self._send(codec.Hello()))
            info = self._await(codec.Info, sent, min(HELLO_RETRY_S, left), count=False)  # a board still booting: no fault
        if not isinstance(info, codec.Info):
            raise NoReplyError(f"I/O board did not answer HELLO within boot_ms {self._settings.boot_ms:g} "
                              f"(wrong port, or board not running protocol v{codec.PROTOCOL_VERSION}?)")
        if info.protocol_version != codec.PROTOCOL_VERSION:
            raise DeviceError(f"I/O board speaks protocol v{info.protocol_version}, rig speaks v{codec.PROTOCOL_VERSION}")
        self._configure(codec.Configure(watchdog_ms=self._settings.watchdog_ms), f"watchdog_ms={self._settings.watchdog_ms}")
        self.info = info
        return info

    def configure_outputs(self, outputs: Sequence[codec.ConfigureOutput]) -> None:
        """CONFIGURE_OUTPUT each of ``outputs`` (checked against INFO first; ``DeviceError`` names the refusal)."""
        assert self.info is not None, "open() first"
        for output in outputs:
            reason = self.info.check_output(output)
            if reason is not None:
                raise DeviceError(f"I/O board cannot configure {reason}")
            self._configure(output, f"output {output.index} as {output.kind.name} [{output.minimum}, {output.maximum}] safe {output.safe}")

    def _configure(self, message: codec.Message, what: str) -> None:
        ack = self._await(codec.Ack, {self._send(message)})
        if not isinstance(ack, codec.Ack):
            wait_s = max(self._timeout_s, OPEN_TIMEOUT_S)
            name = re.sub(r"(?<=[a-z])(?=[A-Z])", "_", type(message).__name__).upper()  # ConfigureOutput: CONFIGURE_OUTPUT
            raise NoReplyError(f"I/O board did not answer {name} {what} within {wait_s:g} s")
        if ack.code != codec.ACK_OK:
            raise DeviceError(f"I/O board refused {what}: {ACK_REASONS.get(ack.code, f'ACK code {ack.code}')}")

    # -- per cycle ------------------------------------------------------------------
    @property
    def pending(self) -> bool:
        """A REQUEST_SAMPLE is outstanding."""
        return self._pending is not None

    def request(self) -> None:
        """Send REQUEST_SAMPLE (an unanswered previous request is given up first)."""
        if self._pending is not None:
            self.give_up()
        self._pending = self._send(_REQUEST_SAMPLE)

    def give_up(self) -> None:
        """Stop waiting for the outstanding reply (counted as a timeout)."""
        self.stats.timeouts += 1
        self._pending = None

    def receive(self) -> list[BoardReading]:
        """Decode what arrived (no waiting); the SAMPLE answering the outstanding request, if it came."""
        data = self.transport.read(0)
        if data:
            self._decoder.receive_data(data)
        readings = []
        while (event := self._decoder.next_event()) is not None:
            if not isinstance(event, codec.Sample):
                continue
            if self.info is not None and len(event.counts) != self.info.n_encoders:  # not the SAMPLE INFO announced
                self.stats.decoder.payload_errors += 1
                continue
            if self._pending is not None and event.seq == self._pending:
                self._pending = None
                readings.append(self._reading(event))
            elif self._pending is not None and 0 < (self._pending - event.seq) & 0xFFFF < SEQ_WINDOW:
                self.stats.stale += 1
            else:
                self.stats.out_of_order += 1
        return readings

    def _reading(self, sample: codec.Sample) -> BoardReading:
        self.stats.samples += 1
        t_host_ns = self._clock_ns()
        return BoardReading(
            seq=sample.seq,
            t_host_ns=t_host_ns,
            t_device_ns=self._unwrap_us(sample.t_us, t_host_ns) * 1000,
            counts=sample.counts,
            status=sample.status,
            last_command_seq=sample.last_command_seq,
            rx_errors=sample.rx_errors,
        )

    def write_outputs(self, values: Sequence[int], enable: bool = True) -> int:
        """COMMAND with ``values`` [mV or µs, per output's kind] from output 0; returns the frame's seq."""
        self.stats.commands += 1
        return self._send(codec.Command(values=tuple(v if -32768 <= v <= 32767 else (32767 if v > 0 else -32768) for v in values),
                                        enable=enable))

    def safe(self) -> None:
        """Every output to its safe value (COMMAND with ENABLE clear). Safe to call at any time, even after errors."""
        try:
            self.write_outputs((), enable=False)
        except DeviceError:
            pass

    def close(self) -> None:
        """Make outputs safe and release the transport (idempotent)."""
        self.safe()
        self.transport.close()

    def _unwrap_us(self, t_us: int, t_host_ns: int) -> int:
        if self._last is not None:
            last, last_host_ns = self._last
            step_us = ((t_us - last + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)  # signed: a wrap is a small step forward
            if step_us < 0 or step_us > (t_host_ns - last_host_ns) / 1e3 + RESTART_JUMP_S * 1e6:
                self.restarted = self.restarted or (last, t_us)
            elif t_us < last:
                self._wraps += 1
        self._last = (t_us, t_host_ns)
        return t_us + (self._wraps << 32)
