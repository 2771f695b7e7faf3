"""The C firmware as a device emulator: the board application on its simulated hardware, behind pipes.

``FirmwareBoardEmulator`` has the interface of ``IOBoardEmulator`` (``feed``,
``next_event_s``, ``emit``; ``info``, ``watchdog_s``, ``output_configs``,
``outputs_raw``, ``enabled``, ``status``, ``rx_errors``) but every byte is
answered by ``firmware/build/ioboard-sim`` (``make firmware``): the portable
core of ``firmware/src`` linked against ``firmware/host/hal_sim.c``. One
synchronous exchange per call (firmware/host/sim_main.c): "the clock is now
t_us, here are the host's bytes" → (when the board latches its counters) "where
are the encoders?" → the plant's counts, which the simulated HAL reaches edge
by edge through the firmware's quadrature decoder → the bytes the board sent,
its status, and its output registers. Output changes drive the plant through
the same ``PlantPort`` as the Python emulator, at the time the board made them:
a watchdog expiry at its own microsecond, even when the next exchange is later.
The board's clock is this emulator's clock in whole microseconds.
"""

from __future__ import annotations

import json
import math
import subprocess
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

from drivers.ioboard import codec
from drivers.ioboard.emulator import PlantPort
from rig.errors import DeviceError
from rig.processes import end_at_end_of_input

PROGRAM = Path(__file__).resolve().parents[2] / "firmware" / "build" / "ioboard-sim"
PASS_BYTES = 1024  # host bytes per main-loop pass (one `T` line of ioboard-sim)


def _stop(process: subprocess.Popen) -> None:
    """End the simulator: end of input makes it exit; kill it if it does not."""
    end_at_end_of_input(process)
    process.stdout.close()
    process.stderr.close()


class FirmwareBoardEmulator:
    """The board as the C firmware runs it (see module docstring); ``illegal_transitions`` per encoder from its decoder."""

    def __init__(self, port: PlantPort, clock_s: Callable[[], float], program: Path = PROGRAM) -> None:
        if not program.exists():
            raise DeviceError(f"{program} is missing: build the firmware's host programs with `make firmware`")
        self._port = port
        self._clock_s = clock_s
        self._process = subprocess.Popen([str(program)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                         text=True, bufsize=1)
        weakref.finalize(self, _stop, self._process)
        decoder = codec.FrameDecoder(codec.BOARD_MESSAGES)
        decoder.receive_data(bytes.fromhex(json.loads(self._readline())["info"]))
        info = decoder.next_event()
        assert isinstance(info, codec.Info), info
        self.info = info
        self._t_us = 0
        self._due_us: int | None = None
        self._configs_seen: list[Any] = []
        self.output_configs: list[codec.ConfigureOutput | None] = [None] * info.n_outputs
        self.outputs_raw: list[int] = [0] * info.n_outputs
        self.watchdog_s = 0.0
        self.enabled = False
        self.status = 0
        self.rx_errors = 0
        self.illegal_transitions: list[int] = []
        self._exchange(0.0, b"")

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

    def _readline(self) -> str:
        line = self._process.stdout.readline()
        if not line:
            self._process.wait(timeout=5)
            raise DeviceError(f"ioboard-sim exited ({self._process.returncode}): {self._process.stderr.read().strip()}")
        return line

    def _exchange(self, t_s: float, data: bytes) -> bytes:
        """Main-loop passes of the board at ``t_s`` [s] on ``data``, ``PASS_BYTES`` at a time (what one ``T`` line of
        ``ioboard-sim`` takes: a burst of up to 4096 bytes overflowed its line); applies its output changes to the plant."""
        if len(data) > PASS_BYTES:
            return b"".join(self._exchange(t_s, data[i:i + PASS_BYTES]) for i in range(0, len(data), PASS_BYTES))
        self._t_us = self._micros(t_s)
        self._process.stdin.write(f"T {self._t_us} {data.hex() or '-'}\n")
        while (line := self._readline()).startswith("P?"):
            self._process.stdin.write("P " + " ".join(map(str, self._port.counts(t_s))) + "\n")
        state = json.loads(line)
        if state["outputs"] != self.outputs_raw:
            self.outputs_raw = state["outputs"]
            self._port.drive(self.outputs_raw, t_s)
        if state["config"] != self._configs_seen:
            self._configs_seen = state["config"]
            self.output_configs = [None if c is None else codec.ConfigureOutput(index=i, kind=codec.OutputKind(c[0]), minimum=c[1], maximum=c[2], safe=c[3])
                                   for i, c in enumerate(self._configs_seen)]
        self.status = state["status"]
        self.enabled = bool(self.status & codec.STATUS_ENABLED)
        self.rx_errors = state["rx_errors"]
        self.watchdog_s = state["watchdog_us"] / 1e6
        self.illegal_transitions = state["illegal"]
        self._due_us = None if state["due_in_us"] < 0 else self._t_us + state["due_in_us"]
        return bytes.fromhex(state["tx"])
