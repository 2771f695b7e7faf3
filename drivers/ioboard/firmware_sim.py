"""The C firmware as a device emulator: the board application on its simulated hardware, in this process.

``FirmwareBoardEmulator`` has the interface of ``IOBoardEmulator`` (``feed``,
``next_event_s``, ``emit``; ``info``, ``watchdog_s``, ``output_configs``,
``outputs_raw``, ``enabled``, ``status``, ``rx_errors``) but every byte is
answered by ``firmware/build/libioboard-sim.so`` (``make firmware``): the
portable core of ``firmware/src`` linked against ``firmware/host/hal_sim.c``,
loaded with ``ctypes``; each emulator is one board of its own
(``firmware/host/sim_lib.h``). One call per exchange: "the clock is now t_us,
here are the host's bytes" → (when the board latches its counters) "where are
the encoders?", a call back into Python for the plant's counts, which the
simulated HAL reaches edge by edge through the firmware's quadrature decoder →
the bytes the board sent, its status, and its output registers. Output changes
drive the plant through the same ``PlantPort`` as the Python emulator, at the
time the board made them: a watchdog expiry at its own microsecond, even when
the next exchange is later. The board's clock is this emulator's clock in
whole microseconds.

``$RIG_IOBOARD_SIM_LIBRARY`` names another build of the library (the tests run
whole runs on ``libioboard-sim-asan.so``, built with the sanitizers, in a
process that preloads ASan).
"""

from __future__ import annotations

import ctypes
import functools
import math
import os
from collections.abc import Callable
from pathlib import Path

from drivers.ioboard import codec
from drivers.ioboard.emulator import PlantPort
from rig.errors import DeviceError

LIBRARY = Path(__file__).resolve().parents[2] / "firmware" / "build" / "libioboard-sim.so"
PASS_BYTES = 1024  # host bytes per main-loop pass: the replies to 1024 bytes of requests fit the board's 4096-byte transmit FIFO
TX_BYTES = 4096  # the simulated board's transmit FIFO
OUTPUTS = 8  # IOB_BOARD_OUTPUTS
ENCODERS = 3  # IOB_BOARD_ENCODERS

_Outputs8 = ctypes.c_int16 * OUTPUTS
_Flags8 = ctypes.c_uint8 * OUTPUTS


class _Report(ctypes.Structure):
    """``iob_sim_report_t`` (firmware/host/sim_lib.h)."""

    _fields_ = [("status", ctypes.c_uint8), ("outputs_changed", ctypes.c_uint8), ("config_changed", ctypes.c_uint8),
                ("configured", _Flags8), ("kind", _Flags8), ("minimum", _Outputs8), ("maximum", _Outputs8),
                ("safe", _Outputs8), ("outputs", _Outputs8), ("last_command_seq", ctypes.c_uint16),
                ("rx_errors", ctypes.c_uint32), ("watchdog_us", ctypes.c_uint32), ("due_in_us", ctypes.c_int32),
                ("illegal", ctypes.c_uint32 * ENCODERS)]


_ON_LATCH = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.POINTER(ctypes.c_int32))


@functools.cache
def _library(path: Path) -> ctypes.PyDLL:
    """The library at ``path``, its functions typed; ``DeviceError`` when it is missing or its report is not ``_Report``."""
    if not path.exists():
        raise DeviceError(f"{path} is missing: build the firmware's host programs with `make firmware`")
    lib = ctypes.PyDLL(str(path))  # holds the GIL through each call: one board runs at a time (sim_select), whatever the threads
    lib.iob_sim_report_bytes.restype = ctypes.c_size_t
    if lib.iob_sim_report_bytes() != ctypes.sizeof(_Report):
        raise DeviceError(f"{path}: its iob_sim_report_t has {lib.iob_sim_report_bytes()} bytes, firmware_sim's copy "
                          f"{ctypes.sizeof(_Report)}: rebuild it with `make firmware`, or mend the copy")
    lib.iob_sim_open.restype = ctypes.c_void_p
    lib.iob_sim_open.argtypes = [_ON_LATCH, ctypes.c_void_p]
    lib.iob_sim_close.restype = None
    lib.iob_sim_close.argtypes = [ctypes.c_void_p]
    lib.iob_sim_info.restype = ctypes.c_size_t
    lib.iob_sim_info.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    lib.iob_sim_exchange.restype = ctypes.c_size_t
    lib.iob_sim_exchange.argtypes = [ctypes.c_void_p, ctypes.c_uint64, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_char_p,
                                     ctypes.c_size_t, ctypes.POINTER(_Report)]
    return lib


def library_path() -> Path:
    """The library the emulators load: ``$RIG_IOBOARD_SIM_LIBRARY`` if set, else ``LIBRARY``."""
    return Path(os.environ.get("RIG_IOBOARD_SIM_LIBRARY") or LIBRARY)


class FirmwareBoardEmulator:
    """The board as the C firmware runs it (see module docstring); ``illegal_transitions`` per encoder from its decoder."""

    def __init__(self, port: PlantPort, clock_s: Callable[[], float], library: Path | None = None) -> None:
        self._lib = _library(library or library_path())
        self._port = port
        self._clock_s = clock_s
        self._latch_t_s = 0.0  # the time of the exchange under way: where the plant's counts are asked
        self._latch_error: BaseException | None = None
        self._on_latch = _ON_LATCH(self._positions)  # kept: the board calls it for as long as it lives
        handle = self._lib.iob_sim_open(self._on_latch, None)
        if not handle:
            raise DeviceError("the firmware emulator could not allocate its board")
        self._handle = handle
        self._tx = ctypes.create_string_buffer(TX_BYTES)
        self._report = _Report()
        self._report_ref = ctypes.byref(self._report)
        n = self._lib.iob_sim_info(self._tx, TX_BYTES)
        decoder = codec.FrameDecoder(codec.BOARD_MESSAGES)
        decoder.receive_data(ctypes.string_at(self._tx, n))
        info = decoder.next_event()
        assert isinstance(info, codec.Info), info
        self.info = info
        self._t_us = 0
        self._due_us: int | None = None
        self.output_configs: list[codec.ConfigureOutput | None] = [None] * info.n_outputs
        self.outputs_raw: list[int] = [0] * info.n_outputs
        self._exchange(0.0, b"")

    def __del__(self) -> None:
        handle, self._handle = getattr(self, "_handle", None), None
        if handle:
            self._lib.iob_sim_close(handle)

    @property
    def status(self) -> int:
        """SAMPLE's status bits after the latest exchange."""
        return self._report.status

    @property
    def enabled(self) -> bool:
        """Whether the outputs are ENABLED (driven by COMMAND values)."""
        return bool(self._report.status & codec.STATUS_ENABLED)

    @property
    def rx_errors(self) -> int:
        """Frames the board dropped (CRC, length, type, payload)."""
        return self._report.rx_errors

    @property
    def watchdog_s(self) -> float:
        """The command watchdog's timeout [s]."""
        return self._report.watchdog_us / 1e6

    @property
    def illegal_transitions(self) -> list[int]:
        """Illegal quadrature transitions per encoder, from the firmware's decoder."""
        return list(self._report.illegal)

    def feed(self, data: bytes) -> bytes:
        """Host bytes received now; returns the board's answers."""
        now = self._clock_s()
        t_us = self._micros(now)
        if self._due_us is not None and self._due_us < t_us:  # the watchdog expired between exchanges: at its time
            self._exchange(self._due_us / 1e6, b"")
        return self._exchange(now, data)

    def next_event_s(self) -> float | None:
        """When the board's watchdog expires, if outputs are enabled."""
        return None if self._due_us is None else self._due_us / 1e6

    def emit(self) -> bytes:
        """Let the board's main loop run now (the watchdog); it sends nothing by itself."""
        return self._exchange(self._clock_s(), b"")

    def _micros(self, t_s: float) -> int:
        """The board clock [µs] at time ``t_s`` [s]: whole µs (a float a hair below one counts as it), never backwards."""
        return max(self._t_us, math.floor(t_s * 1e6 + 1e-3))

    def _positions(self, _context: int | None, counts: ctypes.Array) -> None:
        """The board latches its counters: the plant's counts at the exchange's time (on an error, raised after the call, the
        encoders stay where they were: hal_sim starts from their counts)."""
        try:
            for i, c in enumerate(self._port.counts(self._latch_t_s)):
                counts[i] = c  # int32_t, wrapping: the board's counters
        except BaseException as exc:  # a ctypes callback cannot raise through C: kept for _exchange
            self._latch_error = exc

    def _exchange(self, t_s: float, data: bytes) -> bytes:
        """Main-loop passes of the board at ``t_s`` [s] on ``data``, ``PASS_BYTES`` at a time; applies its output changes
        to the plant."""
        if len(data) > PASS_BYTES:
            return b"".join(self._exchange(t_s, data[i:i + PASS_BYTES]) for i in range(0, len(data), PASS_BYTES))
        self._t_us = self._micros(t_s)
        self._latch_t_s = t_s
        n = self._lib.iob_sim_exchange(self._handle, self._t_us, data, len(data), self._tx, TX_BYTES, self._report_ref)
        if self._latch_error is not None:
            error, self._latch_error = self._latch_error, None
            raise error
        report = self._report
        if report.outputs_changed:
            self.outputs_raw = list(report.outputs)
            self._port.drive(self.outputs_raw, t_s)
        if report.config_changed:
            self.output_configs = [codec.ConfigureOutput(index=i, kind=codec.OutputKind(report.kind[i]), minimum=report.minimum[i],
                                                         maximum=report.maximum[i], safe=report.safe[i]) if report.configured[i] else None
                                   for i in range(OUTPUTS)]
        self._due_us = None if report.due_in_us < 0 else self._t_us + report.due_in_us
        return ctypes.string_at(self._tx, n)
