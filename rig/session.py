"""One experiment run: backend + drivers + safety + fixed-rate loop + MCAP log, end to end.

Every cycle: send each polled device its request → gather replies and
streamed samples from all devices (none blocks another) → the supervisor's
decision (``rig.supervisor``: arming, each device's sample age, device alarms,
the envelope) → step the experiment on the latest values (or hold the last
outputs, or write the safe values) → clamp and slew-limit → write each device →
log the cycle's rows; each device's samples are logged at the device's own
rate. Whatever ends the run (completion, a trip, a stale or dead device, a
stalled loop, an e-stop, Ctrl-C/SIGTERM), outputs are made safe and the log is
finalized with the timing statistics, the device health counters and the
reason the run stopped.
"""

from __future__ import annotations

import contextlib
import datetime
import math
import os
import platform
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mcap
import numpy as np
import scipy

import rig
from drivers.clockdrift import DriftEstimator
from drivers.device import ChannelSpec, DeviceSample
from drivers.transport import Reconnectable, wait_readable
from plants import kernels
from plants import registry as plant_registry
from rig import attitude, hostinfo, liveview, ports, realtime, schema
from rig.backends import Backend, open_backend
from rig.clock import VIRTUAL_BACKENDS
from rig.columns import ColumnChannel
from rig.config import RigConfig
from rig.errors import DeviceError, SimulationError
from rig.faults import Fault
from rig.latest import LatestValues
from rig.logfile import LogWriter
from rig.logread import CLOSING
from rig.loop import STOP, CycleTiming, TimingRecorder, TimingStats, run as run_loop
from rig.plancheck import DEFAULT_MAX_DURATION_S, check_limited, check_plan, check_wiring
from rig.runcontrol import Control
from rig.safety import Envelope
from rig.supervisor import State, StreamPolicy, Supervisor
from rig.watchdog import HostWatchdog, stall_limit_s

ESTOP_REASON = "estop"  # the stop request ``rig estop`` makes (SIGUSR1)
_SUMMARY_ATTRIBUTE = "rig_run_summary"  # where ``run`` leaves its summary on the error it re-raises
CLOCK_JUMP_NS = 100_000_000  # a device clock moving this much against the host between two samples is a jump
REPLY_FRACTION = 0.8  # a polled device's reply may take this share of the loop period at most
BLOCKS_PER_SECOND = 4  # column blocks per channel per second of run time …
MIN_BLOCK_ROWS = 10  # … but never fewer rows than this in a block
LOCKSTEP_BLOCK_ROWS = 250  # … and on a virtual clock never fewer than this (see rows_per_block)

TIMING_FIELDS = {
    "t_ns": ("integer", "scheduled start [ns since run start]"),
    "cycle": ("integer", "cycle number"),
    "start_error_ns": ("integer", "actual − scheduled start [ns] (the start error)"),
    "compute_ns": ("integer", "wall time of the cycle body [ns]"),
    "overrun": ("boolean", "cycle ended after the next scheduled start"),
    "latency_ns": ("integer", "receive time of the newest sample that arrived this cycle → this cycle's commands written [ns]; "
                              "-1: no sample arrived this cycle, or nothing was written"),
}


def field_name(channel: str, unit: str) -> str:
    """Log field of a channel value: name + unit suffix (``elevation_rad``, ``rate_rad_s``)."""
    suffix = unit.replace("/", "_").replace(" ", "") if unit else ""
    return f"{channel}_{suffix}" if suffix else channel


@dataclass(frozen=True)
class RunSummary:
    """What a run did: ``stop_reason`` (completed | aborted | prearm_failed | device_stale | envelope_trip | estop |
    board_watchdog | device_restarted | loop_stall | interrupted | error),
    ``stop_detail`` (which device or channel, and why), the experiment's ``metrics``;
    ``duration_s`` is the run time its cycles spanned (``timing.ticks`` periods: the cycles and the ticks skipped
    after overruns; a run ends at its plan's last tick either way), ``speed_x`` that per wall second; ``log`` is None when the run stopped before its
    devices were open (no log is written then, and an existing file at the path is left as it was); ``rrd`` the live
    recording ``view`` wrote (None: no ``view``, or a viewer opened instead)."""

    experiment: str
    backend: str
    log: str | None
    stop_reason: str
    stop_detail: str
    metrics: dict[str, Any]
    cycles: int
    duration_s: float
    wall_s: float
    speed_x: float
    saturated_cycles: int
    dropped_log_messages: int
    timing: TimingStats
    device_stats: dict[str, Any]
    rrd: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """Plain data (JSON)."""
        out = dict(self.__dict__)
        out["timing"] = self.timing.as_dict()
        return out


def software_versions() -> dict[str, str]:
    """Versions of rig and of the libraries that shape its numbers."""
    return {
        "rig": rig.__version__,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "mcap": mcap.__version__,
        "platform": platform.platform(),
        "cpu": cpu_kind(),
    }


def cpu_kind() -> str:
    """The CPU's model and the vector extensions that change BLAS/LAPACK's last bits (``avx512f``, ``avx2``, ``fma``)."""
    model, flags = kernels.cpu()
    return " ".join([model, *(f for f in ("avx512f", "avx2", "fma") if f in flags)])


def rows_per_block(rate_hz: float, virtual: bool = False) -> int:
    """Rows of a column block for a stream at ``rate_hz``: a quarter second, at least ``MIN_BLOCK_ROWS``; on a
    ``virtual`` clock at least ``LOCKSTEP_BLOCK_ROWS``, since a lockstep run's quarter second passes in a few ms
    and every block costs the loop a conversion, a pickle and a pipe write."""
    rows = max(MIN_BLOCK_ROWS, round(rate_hz / BLOCKS_PER_SECOND))
    return max(rows, LOCKSTEP_BLOCK_ROWS) if virtual else rows


class RunLog:
    """The run's log channels, built from the devices' exported channels.

    Per loop cycle: ``/sensors`` (latest value of every sensor channel),
    ``/commands`` (and, last, the safe values written as the devices closed:
    ``close_commands``), ``/experiment/<name>``, ``/loop/timing``. Per device sample,
    at the device's own rate: ``/devices/<name>/sample``. Events on
    ``/events`` (``foxglove.Log``). Attitude (``rig.attitude``) as
    ``foxglove.FrameTransform`` channels under ``/tf/``, computed from the
    ``/sensors`` rows by the log writer process.
    """

    def __init__(self, log: LogWriter, cfg: RigConfig, experiment: Any, devices: dict[str, Any], specs: list[ChannelSpec],
                 virtual: bool = False) -> None:
        rows = rows_per_block(cfg.rate_hz, virtual)
        self.log = log
        self.sensor_fields = {s.name: field_name(s.name, s.unit) for s in specs if s.direction == "sensor"}
        self.command_fields = {s.name: field_name(s.name, s.unit) for s in specs if s.direction == "command"}
        sensor_schema = {
            "t_ns": ("integer", "scheduled cycle time [ns since run start]"),
            "t_rx_ns": ("integer", "host receive time of the newest device sample [ns since run start]"),
        }
        for spec in specs:
            if spec.direction == "sensor":
                sensor_schema[self.sensor_fields[spec.name]] = ("number", f"{spec.name} [{spec.unit}], latest sample: {spec.description}")
        command_schema = {"t_ns": ("integer", "scheduled cycle time [ns since run start]")}
        for spec in specs:
            if spec.direction == "command":
                fname = self.command_fields[spec.name]
                command_schema[fname] = ("number", f"{spec.name} [{spec.unit}] as written, after clamping (safe: {spec.safe:g})")
                command_schema[fname + "_requested"] = ("number", f"{spec.name} [{spec.unit}] as the experiment asked")
        command_schema["saturated"] = ("boolean", "any command clamped by its channel's limits this cycle")
        command_schema["t_tx_ns"] = ("integer", "host time the cycle's last device write returned [ns since run start]")
        command_schema[CLOSING] = ("boolean", "no cycle's row: the safe values written as the loop ended (t_ns) and as the "
                                              "devices closed (its last write returned at t_tx_ns); NaN: a channel whose "
                                              "device's link dropped its safe value, not made safe")
        # Each channel's first block is shorter by its share of a block: no two end in the same cycle, so the
        # conversion of a finished block (~0.1 ms each) never lands on one cycle several times over.
        n = 4 + len(devices)

        def staggered(k: int, block: int) -> int:
            return max(1, block * (k + 1) // n)

        self.sensors = ColumnChannel(log, "/sensors", "rig.Sensors", sensor_schema, rows, staggered(0, rows))
        self.commands = ColumnChannel(log, "/commands", "rig.Commands", command_schema, rows, staggered(1, rows))
        self.experiment = ColumnChannel(
            log, f"/experiment/{experiment.name}", experiment.record_title, experiment.record_fields, rows, staggered(2, rows)
        )
        self.timing = ColumnChannel(log, "/loop/timing", "rig.LoopTiming", TIMING_FIELDS, rows, staggered(3, rows))
        self.device_samples = {}
        for k, (name, device) in enumerate(devices.items(), start=4):
            block = rows_per_block(device.rate_hz or cfg.rate_hz, virtual)
            self.device_samples[name] = ColumnChannel(log, f"/devices/{name}/sample", device.raw_title, device.raw_fields, block,
                                                      staggered(k, block))
        self._events = log.log_channel("/events")
        for recipe in attitude.plan(specs, self.sensor_fields, str(getattr(cfg.plant.params, "joint_order", "zxy"))):
            log.transform_channel(recipe.topic, self.sensors.id, recipe.as_dict())

    def event(self, t_ns: int, level: str, kind: str, message: str) -> None:
        """Log one event row."""
        self.log.write(self._events, t_ns, {"level": level, "kind": kind, "message": message})

    def close_commands(self, t_ns: int, t_tx_ns: int, made_safe: dict[str, float]) -> None:
        """The last ``/commands`` row, flagged ``closing``: the safe values ``made_safe`` [channel unit] written as the
        loop ended and as the devices closed, from ``t_ns`` to ``t_tx_ns`` [ns since run start], as written and as requested; a command channel
        not in ``made_safe`` (its device's link dropped what its close wrote) is NaN, nothing claimed for it."""
        row: dict[str, Any] = {"t_ns": t_ns, "saturated": False, "t_tx_ns": t_tx_ns, CLOSING: True}
        for channel, fname in self.command_fields.items():
            row[fname] = row[fname + "_requested"] = made_safe.get(channel, math.nan)
        self.commands.add(row)

    def flush_blocks(self) -> None:
        """Write every open column block (at the end of a run)."""
        for channel in (self.sensors, self.commands, self.experiment, self.timing, *self.device_samples.values()):
            channel.flush()


def safe_values(specs: list[ChannelSpec]) -> dict[str, float]:
    """Every command channel's safe value [channel unit] (what the devices are left at when they close)."""
    return {s.name: s.safe for s in specs if s.direction == "command"}


class _Cycle:
    """The body of one loop cycle, with the state it carries between cycles.

    Order: every device's request → poll all devices until none awaits a reply
    (or the reply deadline) → the supervisor's decision (``rig.supervisor``:
    arming, stream ages, device alarms, envelope) → the experiment's commands
    (run), the last ones (hold) or the safe values → clamp and slew-limit →
    write. ``reply_budget_ns`` bounds the wait so a silent device cannot hold
    the cycle past its period; on a wall clock a host watchdog thread makes the
    outputs safe if no cycle completes within its limit.
    """

    def __init__(self, run_log: RunLog, backend: Backend, experiment: Any, control: Control, cfg: RigConfig,
                 specs: list[ChannelSpec], period_ns: int, progress: Callable[[float, float], None] | None,
                 faults: Sequence[Fault] = ()) -> None:
        envelope = Envelope(cfg.limits)
        self.log = run_log
        self.backend = backend
        self.devices = list(backend.devices.items())
        self.experiment = experiment
        self.control = control
        self.envelope = envelope
        self.duration_s = experiment.duration_s()
        self.progress = progress
        self.stop = "completed"
        self.stop_detail = ""
        self.emulator_exit: str | None = None  # how the device emulator process ended, once seen (check_emulator)
        self.links_down: set[str] = set()  # devices whose port is lost (link_lost, not yet link_back)
        self.saturated = 0
        self.latency_ns = self.cycle_rx_ns = -1
        self.prepared = False
        self.requested_ns = 0  # when this cycle's polled requests went out [ns]
        self.latest = LatestValues(specs)
        self.safe = safe_values(specs)
        self.safe_at_ns: int | None = None  # when the loop's end commanded every output safe (``end``) [clock ns]
        self.written = dict(self.safe)
        self.last_rx_ns = {name: 0 for name in backend.devices}
        self.drift = {name: DriftEstimator() for name in backend.devices}
        self.clock_offset_ns: dict[str, int] = {}
        self.clock_jumps = {name: 0 for name in backend.devices}
        self.nan_command: str | None = None
        self.reconnects = {name: 0 for name in backend.devices}
        self.received = {name: False for name in backend.devices}
        self.resuming: set[str] = set()  # devices reopened that have not delivered a sample since: outputs stay safe
        self.period_s = period_ns * 1e-9
        policies = {name: StreamPolicy.for_device(device.stale_s, cfg.devices[name].warn_ms, cfg.devices[name].hold_ms)
                    for name, device in self.devices}
        self.supervisor = Supervisor(policies, envelope, cfg.safety.prearm_timeout_s)
        self.write_lock = threading.Lock()
        self.watchdog: HostWatchdog | None = None
        self.limited = False
        self.stalls = sorted((f.at_s, f.duration_s) for f in faults if f.kind == "stall")  # injected host-loop stalls
        self.reconnectable = {name: isinstance(device.transport, Reconnectable) for name, device in self.devices}  # a Protocol check costs µs
        self.reply_budget_ns = {
            name: min(round(cfg_timeout * 1e6), round(period_ns * REPLY_FRACTION))
            for name, cfg_timeout in backend.timeouts_ms.items()
        }
        self.sensor_row: dict[str, Any] = {fname: None for fname in run_log.sensor_fields.values()}
        self.taken: list[tuple[str, DeviceSample]] = []  # this cycle's device samples, by device name

    def event(self, level: str, kind: str, message: str) -> None:
        self.log.event(self.backend.clock.now_ns(), level, kind, message)

    def drain_control_events(self) -> None:
        """Log what the experiment (or the operator) reported, at the times they reported it."""
        events = self.control.events
        while events:
            t_s, level, kind, message = events.popleft()
            self.log.event(round(t_s * 1e9), level, kind, message)

    def _take(self, name: str, device: Any) -> None:
        samples = device.poll()
        for sample in samples:
            self.latest.update(sample)
            self.taken.append((name, sample))  # logged and clock-checked after the write (off the sensor → command path)
            self.last_rx_ns[name] = sample.t_rx_ns
            self.cycle_rx_ns = max(self.cycle_rx_ns, sample.t_rx_ns)
            self.received[name] = True
        if samples and self.resuming:
            self.resuming.discard(name)
        for event in device.events.drain():
            self.event(event.level, event.kind, f"{name}: {event.message}")
        if self.reconnectable[name]:
            link = device.transport
            for event in link.events.drain():
                self.event(event.level, event.kind, f"{name}: {event.message}")
                if event.kind == "link_lost":
                    self.links_down.add(name)
                elif event.kind == "link_back":
                    self.links_down.discard(name)
            if link.reconnects != self.reconnects[name]:
                self.reconnects[name] = link.reconnects
                self._reopen(name, device)

    def check_emulator(self) -> None:
        """An ``emulator_exited`` event if the device emulator process has ended (emulated backend; asked while a link
        is lost and once as the run ends; ``Backend.emulator_gone`` then removes its pty addresses, so nothing
        reopens through them)."""
        self.emulator_exit = self.backend.emulator_gone()
        if self.emulator_exit is not None:
            self.event("error", "emulator_exited", f"the device emulator process {self.emulator_exit}: its devices will not come back")

    def emulator_note(self) -> str:
        """``(the device emulator process was killed by …)`` for a stop detail if that process has ended, asking once
        more if that is not known yet (``check_emulator``); '' while it runs and on the backends without one."""
        if self.emulator_exit is None:
            self.check_emulator()
        return f"(the device emulator process {self.emulator_exit})" if self.emulator_exit is not None else ""

    def _watch_device_clock(self, name: str, offset_ns: int) -> None:
        """A ``device_clock_jump`` event when device time − receive time moves by more than ``CLOCK_JUMP_NS``."""
        previous = self.clock_offset_ns.get(name)
        self.clock_offset_ns[name] = offset_ns
        if previous is not None and abs(offset_ns - previous) > CLOCK_JUMP_NS:
            self.event("warning", "device_clock_jump", f"{name}: its clock moved {(offset_ns - previous) / 1e6:+.1f} ms "
                                                       "against the host's between two samples; its clock fit starts again")
            self.drift[name] = DriftEstimator()  # a line through the jump is no crystal's drift
            self.clock_jumps[name] += 1

    def _reopen(self, name: str, device: Any) -> None:
        """Repeat the handshake of a device whose port came back (the device restarted in its power-up state).

        The handshake blocks the loop (an Arduino Mega that the open reset answers after its ~1-s bootloader), so
        every output is made safe first and the host watchdog does not count the bounded wait as a stall. A stop
        (Ctrl-C, SIGTERM, ``rig estop``) cuts the wait short (``STOP.unless_stopped``): the run stops at the end of
        this cycle, not seconds later. The outputs stay safe until the device delivers a sample again
        (``resuming``): the supervisor then judges what it reports (a board that restarted trips
        ``device_restarted``; one that stayed powered resumes the run).
        """
        self.write(dict(self.safe))
        self.resuming.add(name)
        try:
            with self.watchdog.paused() if self.watchdog is not None else contextlib.nullcontext():
                done = STOP.unless_stopped(device.open)
        except DeviceError as exc:
            self.event("error", "reopen_failed", f"{name}: handshake after reconnecting failed: {exc}")
        else:
            if done:
                self.event("info", "reopened", f"{name}: handshake repeated after reconnecting; samples resume")
            else:
                self.event("warning", "reopen_interrupted", f"{name}: handshake after reconnecting cut short by the stop")

    def prepare(self, k: int) -> None:
        """Requests out ahead of cycle ``k`` (``request_lead_us``): the polled replies are in when it starts."""
        for _, device in self.devices:
            device.begin_cycle()
        self.prepared = True
        self.requested_ns = self.backend.clock.now_ns()

    def _gather(self) -> None:
        """Requests out (unless ``prepare`` sent them), replies and streamed samples in, without one device blocking another.

        A polled reply is waited for up to its budget from when its request went out (``prepare``'s time when it did).
        Devices awaiting no reply are read first, so the least work stands between a reply's arrival and the write.
        A device whose port is lost is not waited for (its request was dropped, and the port has nothing to wait on).
        """
        clock = self.backend.clock
        if not self.prepared:
            for _, device in self.devices:
                device.begin_cycle()
            self.requested_ns = clock.now_ns()
        self.prepared = False
        start = self.requested_ns
        waiting = []
        for name, device in self.devices:  # streamed samples first: a polled reply, taken last, is the freshest data
            if device.awaiting():
                waiting.append((name, device))
            else:
                self._take(name, device)
        while True:
            for name, device in waiting:
                self._take(name, device)
                if name in self.links_down and device.awaiting():
                    device.missed()  # its request went to a lost port: no reply can come
            waiting = [(name, device) for name, device in waiting if device.awaiting()]
            if not waiting:
                return
            now = clock.now_ns()
            deadline = start + min(self.reply_budget_ns[name] for name, _ in waiting)
            if now >= deadline or clock.virtual:
                for _, device in waiting:
                    device.missed()
                for name, device in self.devices:  # what the others streamed meanwhile
                    self._take(name, device)
                return
            wait_readable([device.transport for _, device in waiting], (deadline - now) * 1e-9)

    def _ages(self, t_ns: int) -> dict[str, float | None]:
        """Each device's newest sample age [s], None before its first sample."""
        return {name: None if not self.received[name] else (t_ns - self.last_rx_ns[name]) * 1e-9 for name, _ in self.devices}

    def _commands(self, action: str, t_s: float) -> tuple[dict[str, float], dict[str, float], dict[str, Any] | None]:
        """(requested, written, the experiment's record) for the supervisor's ``action``: run → the experiment's,
        clamped and slew-limited; hold → the last written; safe → every safe value (no record)."""
        if action == "hold":
            return dict(self.written), dict(self.written), None
        if action == "safe":
            return dict(self.safe), dict(self.safe), None
        requested, record = self.experiment.step(t_s, self.latest)
        self.drain_control_events()
        if self.control.stop is not None and self.control.stop[0] == "aborted":
            requested = {}  # an abort's cycle already writes safe values
        record["t_ns"] = round(t_s * 1e9)
        asked = {channel: requested.get(channel, self.safe[channel]) for channel in self.log.command_fields}
        self.nan_command = next((channel for channel, value in asked.items() if math.isnan(value)), None)
        written = {}
        for channel, value in asked.items():
            written[channel], limited = self.envelope.clamp(channel, value, self.safe[channel], self.written[channel], self.period_s)
            self.limited |= limited
        return asked, written, record

    def log_samples(self) -> None:
        """Log the device samples taken since the last call and feed their device times to the drift estimators
        and the clock-jump watch (after the write; and when a run ends between the two)."""
        taken, self.taken = self.taken, []
        for name, sample in taken:
            self.log.device_samples[name].add(sample.raw)
            if sample.t_device_ns is not None and sample.clock:
                self._watch_device_clock(name, sample.t_device_ns - sample.t_rx_ns)
                self.drift[name].add(sample.t_rx_ns, sample.t_device_ns)

    def write(self, commands: dict[str, float]) -> dict[str, float]:
        """Every device gets the cycle's commands (under the lock the host watchdog also takes); what was written.

        Once the host watchdog has made the outputs safe (a stalled loop), they stay safe: a cycle that resumes
        afterwards writes the safe values, not the commands it computed before or during the stall.
        """
        with self.write_lock:
            if self.watchdog is not None and self.watchdog.fired:
                commands = dict(self.safe)
            for _, device in self.devices:
                device.write(commands)
        self.written = commands
        return commands

    def __call__(self, k: int, t_ns: int) -> bool:
        run_log, latest, row = self.log, self.latest, self.sensor_row
        if self.stalls and t_ns >= self.stalls[0][0] * 1e9:
            stall_s = self.stalls.pop(0)[1]  # an injected host stall (``--fault loop.stall@T:D``), which a stop cuts short
            STOP.unless_stopped(lambda: time.sleep(stall_s))
        latest.begin_cycle(t_ns)
        self.latency_ns = self.cycle_rx_ns = -1
        # once a cycle while a port is gone, not once at the loss: a killed emulator's pty hangs up before its process
        # can be waited for; the reopen through its symlink comes 0.1 s after the loss
        if self.links_down and self.emulator_exit is None:
            self.check_emulator()
        self._gather()
        t_s = t_ns * 1e-9
        decision = self.supervisor.step(t_s, self._ages(t_ns), {name: d.alarms() for name, d in self.devices},
                                        latest.received(self.envelope.channels), latest.measured_at_s)
        for level, kind, message in decision.events:
            self.event(level, kind, message)
        self.limited = False
        self.nan_command = None
        requested, commands, record = self._commands("safe" if self.resuming else decision.action, t_s)
        commands = self.write(commands)
        t_tx_ns = self.backend.clock.now_ns()
        self.log_samples()  # logging after the write: it is not on the sensor → command path
        row["t_ns"] = t_ns
        row["t_rx_ns"] = max(self.last_rx_ns.values(), default=t_ns)
        latest.copy_into(row, run_log.sensor_fields)
        run_log.sensors.add(row)
        if record is not None:
            run_log.experiment.add(record)
        command_row: dict[str, Any] = {"t_ns": t_ns, "saturated": self.limited, CLOSING: False}
        for channel, fname in run_log.command_fields.items():
            command_row[fname] = commands[channel]
            command_row[fname + "_requested"] = requested[channel]
        command_row["t_tx_ns"] = t_tx_ns
        self.latency_ns = t_tx_ns - self.cycle_rx_ns if self.cycle_rx_ns >= 0 else -1
        self.control.last_cycle_io_s = (row["t_rx_ns"] * 1e-9, t_tx_ns * 1e-9)
        self.saturated += self.limited
        run_log.commands.add(command_row)
        if self.watchdog is not None:
            self.watchdog.kick()
        if self.progress is not None and k % 50 == 0:
            self.progress(t_s, self.duration_s)
        if self.nan_command is not None:  # its cycle already wrote the channel's safe value
            decision = self.supervisor.trip_now("envelope_trip", f"{self.nan_command}: the experiment asked for NaN (NaN means stop)")
            self.event("error", "envelope_trip", decision.trip.detail)
        if self.watchdog is not None and self.watchdog.fired:  # first: a board watchdog trip after a stall is its consequence
            self.stop = "loop_stall"
            self.stop_detail = (f"no cycle for {self.watchdog.stalled_for_s * 1e3:.1f} ms (limit {self.watchdog.limit_s * 1e3:g} ms; "
                                "a busy machine stalls a loop too: [safety] loop_stall_ms sets the limit)")
            return False
        if decision.trip is not None:
            self.stop, self.stop_detail = decision.trip.reason, decision.trip.detail
            return False
        if self.control.stop is not None:
            self.stop, self.stop_detail = self.control.stop
            return False
        if self.emulator_exit is not None and self.supervisor.state is State.DISARMED:
            # never armed, and its devices will not come back: the pre-arm timeout would only say that a check failed
            self.stop = "device_stale"
            self.stop_detail = f"{', '.join(sorted(self.links_down)) or 'the devices'}: link lost before the run armed"
            return False
        return True  # the loop ends the run at its plan's last tick

    def stop_watching(self) -> None:
        """Stop the host watchdog, if one runs (the loop has ended; idempotent)."""
        if self.watchdog is not None:
            self.watchdog.stop()

    def end(self) -> None:
        """The loop's end (its first act as it ends, however it ends): the host watchdog stops, then every device is
        commanded its safe values at once (``safe_at_ns``, clock ns), before what follows the loop (the collector
        restored, the timing summed, the devices' statistics: 16–27 ms of an emulated 500-Hz hold, during which the
        motors had kept their last command). A write that fails here is left to the devices' close, which writes the
        safe values again and says what it could not make safe."""
        self.stop_watching()
        self.safe_at_ns = self.backend.clock.now_ns()
        with self.write_lock:
            for _, device in self.devices:
                with contextlib.suppress(Exception):
                    device.write(self.safe)

    def on_stall(self, silent_s: float) -> None:
        """The host watchdog's action (its thread): every output safe, logged."""
        if self.write_lock.acquire(timeout=0.1):
            try:
                for _, device in self.devices:
                    device.write(self.safe)
            finally:
                self.write_lock.release()
            self.event("error", "loop_stall", f"no loop cycle for {silent_s * 1e3:.1f} ms: outputs made safe by the host watchdog")
        else:
            self.event("error", "loop_stall", f"no loop cycle for {silent_s * 1e3:.1f} ms and the loop holds the device lock "
                                              "(stuck in a write): the board watchdogs make the outputs safe")


TICK_TOLERANCE = 1e-6  # of a period: a plan that ends this close to a tick runs to it (2.01 s × 100 Hz = 200.99999…)


def cycles_of(duration_s: float, rate_hz: float) -> int:
    """Cycles of a plan of ``duration_s`` [s] at ``rate_hz`` [Hz]: every tick from t = 0 up to its end, the end's own
    tick included even when the product rounds just below it."""
    return math.floor(duration_s * rate_hz + TICK_TOLERANCE) + 1


def run(
    cfg: RigConfig,
    document: dict[str, Any],
    experiment: Any,
    backend_name: str,
    out_path: str,
    *,
    progress: Callable[[float, float], None] | None = None,
    source: str = "",
    overwrite: bool = False,
    max_duration_s: float = DEFAULT_MAX_DURATION_S,
    operator: Any = None,
    faults: Sequence[Fault] = (),
    view: bool = False,
    metadata: dict[str, dict[str, Any]] | None = None,
    end_s: float | None = None,
) -> RunSummary:
    """Run ``experiment`` on ``backend_name`` and log to ``out_path``; returns the summary.

    The plan is checked against the rig first (``rig.plancheck``: a failed
    check raises ``ConfigError`` before anything is opened or written);
    ``operator`` is the operator's input for prompts (default: stdin on the
    bench, none in simulation); ``faults`` are injected by the emulators (``rig.faults``);
    ``view`` streams the run live to rerun from the log writer process (``rig.liveview``: a viewer if
    there is a display, else an ``.rrd`` next to the log);
    ``metadata`` adds records of the caller's (a replay names its source);
    ``end_s`` [s] ends the run at that tick if it comes before the plan's end (the replay of a run that stopped early
    ends where its source did).
    An error that stops the run is raised once the log is finalized, with the run's summary attached
    (``summary_of``). From the end of its loop on, ``rig.loop.STOP`` is shielded: a stop requested then (``rig run``'s
    signal handlers) is only marked, until the caller's ``STOP.reset()``, so nothing cuts the closing short.
    """
    STOP.reset()  # what an earlier run in this process left
    plan = experiment.plan()
    check_plan(plan, cfg, max_duration_s, backend_name)
    period_ns = round(1e9 / cfg.rate_hz)
    n_cycles = cycles_of(plan.duration_s if end_s is None else min(plan.duration_s, end_s), cfg.rate_hz)
    plant = plant_registry.build(cfg.plant)
    check_wiring(experiment.outputs(), experiment.sensors(), cfg, plant, backend_name)
    check_limited(experiment.outputs(), cfg, backend_name)
    recorder = TimingRecorder(period_ns)
    rrd = liveview.live_recording(out_path, overwrite) if view else None
    log = LogWriter(out_path, blocking=backend_name in VIRTUAL_BACKENDS, overwrite=overwrite)
    if view:
        log.view({"rrd": None if rrd is None else str(rrd), "name": Path(out_path).stem})
    spec = cfg.plant
    log.metadata("rig", {"source": source, "name": cfg.name, "document": document})
    log.metadata("experiment", {"name": experiment.name, **experiment.describe(), "checked_plan": schema.dump(plan)})
    log.metadata("plant", {"delay_s": spec.delay_s, "noise_std": spec.noise_std, "seed": spec.seed, **plant.describe()})
    log.metadata("software", software_versions())
    for name, record in (metadata or {}).items():
        log.metadata(name, record)
    log.metadata(
        "run",
        {
            "backend": backend_name,
            "rate_hz": cfg.rate_hz,
            "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(),
            "argv": sys.argv,
            "faults": [f.as_dict() for f in faults],
        },
    )
    log.flush()
    backend: Backend | None = None
    run_log: RunLog | None = None
    cycle: _Cycle | None = None
    stop, stop_detail = "completed", ""
    deferred_error: Exception | None = None  # closing the devices, the emulator's plant or the scoring failed: raised once the log is finalized
    failure: Exception | None = None  # what the run raised: re-raised once the log is finalized
    close_failure: Exception | None = None  # closing the devices failed: no outputs_safe is claimed

    def on_timing(timing: CycleTiming) -> None:
        run_log.timing.add({**timing.__dict__, "latency_ns": cycle.latency_ns})
        log.flush()

    try:
        backend = open_backend(backend_name, cfg, document, faults)
        bench_warnings: list[tuple[str, str]] = []  # (event kind, message): what on the bench may delay samples or cycles
        if not backend.clock.virtual:
            for message in realtime.place_helpers(backend.emulator_pid, log.pid):
                print(f"rig: {message}", file=sys.stderr)
            loop_cpus = realtime.current().cpus or tuple(sorted(os.sched_getaffinity(0)))
            log.metadata("host", hostinfo.facts(loop_cpus))
            if backend_name == "bench":
                bench_warnings = ([("usb_latency_timer", m) for m in ports.latency_timer_warnings(cfg)]
                                  + [("cpu_governor", m) for m in hostinfo.governor_warnings(loop_cpus)])
                for _, message in bench_warnings:
                    print(f"rig: {message}", file=sys.stderr)
        STOP.shielded = True  # from the log's publication to its run records: a Ctrl-C waits for the loop's first check
        log.commit()
        specs = backend.exports()
        log.metadata("channels", {"specs": [schema.dump(spec) for spec in specs]})
        run_log = RunLog(log, cfg, experiment, backend.devices, specs, backend.clock.virtual)
        STOP.shielded = False
        control = Control(backend_name, cfg.rate_hz, lambda: backend.clock.now_ns() * 1e-9, operator)
        experiment.bind(control)
        cycle = _Cycle(run_log, backend, experiment, control, cfg, specs, period_ns, progress, faults)

        def start() -> None:  # the loop's t = 0: clock origin, emulated world, first event, host watchdog
            backend.start()
            log.set_origin(time.time_ns() - backend.clock.now_ns())
            cycle.event("info", "start", f"{experiment.name} on {backend_name}: {n_cycles} cycles at {cfg.rate_hz:g} Hz")
            for kind, message in bench_warnings:
                cycle.event("warning", kind, message)
            if not backend.clock.virtual:
                cycle.watchdog = HostWatchdog(stall_limit_s(period_ns * 1e-9, cfg.safety.loop_stall_ms), cycle.on_stall)
                cycle.watchdog.start()

        run_loop(backend.clock, period_ns, cycle, on_timing=on_timing, recorder=recorder, on_start=start,
                 end_ns=(n_cycles - 1) * period_ns, prepare=cycle.prepare, lead_ns=round(cfg.request_lead_us * 1e3),
                 origin_ns=0,  # ``backend.start`` rebased the clock: cycle times and device receive times share its zero
                 ticks=backend.ticks, on_end=cycle.end)
        stop, stop_detail = cycle.stop, cycle.stop_detail
        unarmed = cycle.supervisor.unarmed_end(backend.clock.now_ns() * 1e-9) if stop == "completed" else None
        if unarmed is not None:  # shorter than the pre-arm timeout and never armed: the experiment never ran
            stop, stop_detail = unarmed.reason, unarmed.detail
            cycle.event("error", unarmed.reason, unarmed.detail)
        stop_detail = f"{stop_detail} {cycle.emulator_note()}".strip()  # a link not reopened (UDP, CAN) says nothing of its loss
    except KeyboardInterrupt as exc:
        estop = bool(exc.args) and exc.args[0] == ESTOP_REASON
        stop = "estop" if estop else "interrupted"
        # who stopped it, and when: ``rig estop``'s SIGUSR1, or the signal ``rig run``'s handlers named (Python's own
        # SIGINT handler names none)
        by = "rig estop" if estop else (str(exc.args[0]) if exc.args else "Ctrl-C")
        stop_detail = by if backend is None else f"{by} at t = {backend.clock.now_ns() * 1e-9:.3f} s"  # (None: while opening)
        if run_log is not None:
            run_log.event(backend.clock.now_ns(), "error" if estop else "warning", stop,
                          "rig estop: outputs made safe, log finalized" if estop else "Ctrl-C / SIGTERM: outputs made safe, log finalized")
    except Exception as exc:  # a device or plant failure: record it, make safe, finalize, then re-raise
        failure = exc
        stop, stop_detail = "error", f"{type(exc).__name__}: {exc}"
        if run_log is not None:
            run_log.event(backend.clock.now_ns(), "error", "exception", stop_detail)
        if cycle is not None:  # a link that fails outright (a CAN adapter's port) when the emulator process died
            stop_detail = f"{stop_detail} {cycle.emulator_note()}".strip()
        raise
    finally:
        STOP.shielded = True  # making the outputs safe and finalizing the log: a signal now changes nothing (``StopRequest``)
        if cycle is not None:
            cycle.stop_watching()
        device_stats = {}
        commands_of: dict[str, list[str]] = {}  # per device, its command channels
        if backend is not None:
            device_stats = {name: schema.dump(d.health) for name, d in backend.devices.items()}
            commands_of = {name: [spec.name for spec in d.exports() if spec.direction == "command"]
                           for name, d in backend.devices.items()}
            if cycle is not None:
                for name, stats in device_stats.items():
                    drift = cycle.drift[name].result()
                    stats["clock"] = schema.dump(drift) if drift is not None else None
                    stats["clock_jumps"] = cycle.clock_jumps[name]  # the fit covers the samples after the last one
                    stats["reconnects"] = cycle.reconnects[name]
                    stats["drained_before_start"] = backend.drained.get(name, 0)  # samples − these = the rows logged
            try:
                backend.close()
            except Exception as exc:  # the log is finalized whatever closing does; the error is raised after
                deferred_error = close_failure = exc
                closing = f"closing the devices failed: {type(exc).__name__}: {exc}"
                # what stopped the run stays its reason; a run that had completed ends in error
                stop, stop_detail = ("error", closing) if stop == "completed" else (stop, f"{stop_detail}; {closing}".lstrip("; "))
                if run_log is not None:
                    run_log.event(backend.clock.now_ns(), "error", "exception", closing)
            if backend.emulator_error is not None and failure is None and deferred_error is None:
                # the emulator process's simulated plant left floating point (known by the time it has ended): as in
                # lockstep, the run stops on that one line, whatever the host saw of it (devices gone stale)
                deferred_error = SimulationError(backend.emulator_error)
                stop, stop_detail = "error", f"SimulationError: {backend.emulator_error}"
                if run_log is not None:
                    run_log.event(backend.clock.now_ns(), "error", "exception", stop_detail)
            for name, stats in device_stats.items():  # known once the emulator process has stopped; None: no pty
                stats["emulator_dropped_bytes"] = backend.emulator_dropped_bytes.get(name)
        if cycle is not None:  # after the backend closed (outputs safe), whatever the log does
            cycle.log_samples()  # a run that ended between a cycle's read and its write: those samples too
            cycle.drain_control_events()
        unsafe = {name: why for name, why in (backend.unsafe if backend is not None else {}).items() if commands_of.get(name)}
        if unsafe:
            said = "; ".join(f"{name} ({', '.join(commands_of[name])}): {why}" for name, why in unsafe.items())
            stop_detail = f"{stop_detail}; outputs not made safe: {said}".lstrip("; ")
            for name, why in unsafe.items():
                device_stats[name]["outputs_left_unsafe"] = why
        if run_log is not None and unsafe:
            run_log.event(backend.clock.now_ns(), "error", "outputs_unsafe", f"not made safe by the host (only the devices' "
                          f"own fail-safes, a board's watchdog, can act): {said}")
        if run_log is not None and close_failure is None:  # also when the run failed before its first cycle
            left = {channel for name in unsafe for channel in commands_of[name]}
            made_safe = {channel: value for channel, value in safe_values(specs).items() if channel not in left}
            if made_safe or not left:
                run_log.event(backend.clock.now_ns(), "info", "outputs_safe", "outputs commanded to their safe values as the devices closed: "
                              + ", ".join(f"{channel} {value:g}" for channel, value in made_safe.items()))
            if made_safe:  # commanded from the loop's end on (``_Cycle.end``), or from the close's start
                first_ns = cycle.safe_at_ns if cycle is not None and cycle.safe_at_ns is not None else backend.closed_ns[0]
                run_log.close_commands(first_ns, backend.closed_ns[1], made_safe)
        if run_log is not None:
            run_log.event(backend.clock.now_ns(), "info", "stop", f"stopped: {stop}" + (f" ({stop_detail})" if stop_detail else ""))
            run_log.flush_blocks()
        stats = recorder.stats()
        try:  # a run that never ran a cycle (its devices did not open) has no metrics, not a table of nulls
            metrics = experiment.metrics() if stats.cycles else {}
        except Exception as exc:  # a bug in the scoring: the log keeps the run and says so; the error is raised after
            metrics = {}
            deferred_error = deferred_error or exc
            if run_log is not None:
                run_log.event(backend.clock.now_ns(), "error", "exception", f"the experiment's metrics failed: {type(exc).__name__}: {exc}")
        summary = RunSummary(
            experiment=experiment.name,
            backend=backend_name,
            log=out_path if log.committed else None,
            stop_reason=stop,
            stop_detail=stop_detail,
            metrics=metrics,
            cycles=stats.cycles,
            duration_s=stats.ticks / cfg.rate_hz,
            wall_s=stats.wall_s,
            speed_x=(stats.ticks / cfg.rate_hz) / stats.wall_s if stats.wall_s > 0 else float("inf"),
            saturated_cycles=cycle.saturated if cycle else 0,
            dropped_log_messages=log.dropped_messages,
            timing=stats,
            device_stats=device_stats,
            rrd=str(rrd) if rrd is not None and log.committed else None,
        )
        log.metadata("metrics", {"experiment": experiment.name, "metrics": metrics})
        log.metadata("timing", stats.as_dict())
        log.metadata("summary", summary.as_dict())
        log.close()
        for error in (failure, deferred_error):
            if error is not None:
                setattr(error, _SUMMARY_ATTRIBUTE, summary)
        if deferred_error is not None and failure is None:  # an error of the run itself is already on its way up
            raise deferred_error
    return summary


def summary_of(error: BaseException) -> RunSummary | None:
    """The summary of the run that ``error`` ended (``run`` attaches it before raising: ``stop_reason``
    ``error``, or the run's own when only its scoring failed), or None when ``error`` came before the run began (its
    plan refused, its log not creatable) or from outside it."""
    return getattr(error, _SUMMARY_ATTRIBUTE, None)
