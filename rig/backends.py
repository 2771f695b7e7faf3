"""The three backends behind one experiment code path: bench, emulated, lockstep.

- ``bench``: the rig file's real ports (opened through the transport
  registry, one per device or per shared ``[buses.X]``), wall clock.
- ``emulated``: the device emulators run in another process behind
  pseudo-terminals (``drivers.emulator_process``), each streaming at its own
  rate in real time; the same drivers talk to them over pyserial (a CAN bus:
  python-can's ``slcan`` interface to an SLCAN adapter emulator), wall clock;
  with a pinned loop, that process runs off the loop's CPUs
  (``emulator_pid``; ``rig.realtime.place_helpers``).
- ``lockstep``: plant and emulators in this process on a virtual clock whose
  event queue runs each emulator's own output times between loop ticks; the
  same codec bytes pass through in-memory links, much faster than real time.
- ``replay``: no plant and no emulators — each device delivers the sensor
  samples a log recorded, at their logged receive times, on a virtual clock
  (``rig.replaydevices``); the log is the document's ``replay.source``
  (``rig replay LOG --mode controller`` sets it).

Backends are a registry (``BACKENDS``); replay is one more entry.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from drivers import faulty, registry
from drivers.device import ChannelSpec, link_write_losses
from drivers.sim_world import SimWorld
from drivers.transport import LoopbackLink
from rig.clock import Clock, VirtualClock, WallClock
from rig.config import RigConfig
from rig.errors import ConfigError, DeviceError, NoReplyError
from rig.faults import Fault
from rig import logread, ports
from rig.processes import end_at_end_of_input, spawn_shielded
from rig.replaydevices import Recording, ReplayDevice, source_of

if TYPE_CHECKING:
    from drivers.canbus import LockstepCanBus

START_DRAIN_PASSES = 5  # passes over the devices before t = 0 that take in (and drop) what arrived since they opened


@dataclass
class Backend:
    """Open devices (``drivers.device.Device`` by name), the clock they share, and what to close."""

    name: str
    clock: Clock
    devices: dict[str, Any]
    timeouts_ms: dict[str, float]
    world: SimWorld | None = None
    emulators: dict[str, Any] = field(default_factory=dict)
    drained: dict[str, int] = field(default_factory=dict)  # samples each device delivered before t = 0, dropped (start)
    emulator_dropped_bytes: dict[str, int] = field(default_factory=dict)  # per device behind a pty: its output lost (close)
    ports: dict[str, str] = field(default_factory=dict)  # per device on a real or pty port: where it was opened (errors)
    ticks: list[int] | None = None  # the loop ticks to run when not every one: a replay runs its source's logged cycles
    emulator_error: str | None = None  # the error line the device emulator process stopped on (its simulated plant diverged)
    unsafe: dict[str, str] = field(default_factory=dict)  # per device whose link dropped its safe command as it closed: why
    closed_ns: tuple[int, int] | None = None  # the devices' close, when their safe values were written: (start, end) [ns on clock]
    _process: subprocess.Popen | None = field(default=None, repr=False)
    _emulator_folder: str | None = field(default=None, repr=False)  # the emulator process's pty addresses

    @property
    def emulator_pid(self) -> int | None:
        """The device emulators' process (emulated backend), else None."""
        return self._process.pid if self._process is not None else None

    def emulator_gone(self) -> str | None:
        """How the device emulator process ended, if it has ("was killed by SIGKILL", "exited with code 1"); None
        while it runs, and on the backends without one.

        Once it has ended, its folder of pty addresses is removed: a port reopened through one of its symlinks could
        reach a pseudo-terminal the system has since given to another program, so its devices are gone for good,
        as a pulled cable's.
        """
        if self._process is None or self._process.poll() is None:
            return None
        if self._emulator_folder is not None:
            shutil.rmtree(self._emulator_folder, ignore_errors=True)
            self._emulator_folder = None
        code = self._process.returncode
        return f"was killed by {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"

    def exports(self) -> list[ChannelSpec]:
        """Every open device's exported channels."""
        return [spec for device in self.devices.values() for spec in device.exports()]

    def start(self) -> None:
        """The loop starts now: the run's clock takes its zero here, and the emulator process starts its world clock.

        On a wall clock, what the devices received since they opened is taken in first and dropped: it is from
        before the run, and a CAN bus open for a while holds hundreds of frames (three 500-Hz encoders and four
        ESCs queue ~250 in the ~0.15 s before the loop) whose decoding stalled the first cycle for 13–49 ms, past
        the host watchdog's limit. Their decoders still see every frame, so no transfer counts as lost. Frames
        keep arriving while the backlog is decoded: passes repeat until one takes nothing (at most
        ``START_DRAIN_PASSES``). ``drained`` counts, per device, the samples dropped so: its health's ``samples``
        counts them too.
        """
        self.drained = {name: 0 for name in self.devices}
        if not self.clock.virtual:
            for _ in range(START_DRAIN_PASSES):
                taken = {name: len(device.poll()) for name, device in self.devices.items()}  # every device, each pass
                for name, n in taken.items():
                    self.drained[name] += n
                if not any(taken.values()):
                    break
        self.clock.rebase()
        if self._process is not None:
            self._process.stdin.write("start\n")
            self._process.stdin.flush()

    def close(self) -> None:
        """Make every output safe, close the drivers and stop the emulator process (idempotent).

        A device whose close raises does not keep the others from closing (their outputs safe) nor the emulator
        process from stopping: the first such error is raised afterwards, noting the device. A device whose link
        dropped what its close wrote (a serial port gone, unplugged: ``link_write_losses``) was not made safe by the
        host: ``unsafe`` says why, by device. The emulator process tells, as it stops, what each device's pty could
        not take while the host did not read (``emulator_dropped_bytes``, by device; none if it died first).
        ``closed_ns`` is when the devices closed: from the first close's start to the last one's return.
        """
        failure: Exception | None = None
        started_ns = self.clock.now_ns()
        for name, device in self.devices.items():
            transport = getattr(device, "transport", None)
            before = link_write_losses(transport)
            try:
                device.close()
            except Exception as exc:
                exc.add_note(f"while closing device {name!r}")
                failure = failure or exc
            lost = {kind: n - before[kind] for kind, n in link_write_losses(transport).items() if n > before[kind]}
            if lost:
                where = f" {self.ports[name]}" if name in self.ports else ""
                self.unsafe[name] = (f"its link{where} was gone as it closed: its safe command was dropped ("
                                     + ", ".join(f"{n} {kind.removeprefix('dropped_write_')}" for kind, n in lost.items()) + " of it)")
        if self.devices:
            self.closed_ns = (started_ns, self.clock.now_ns())
        self.devices = {}
        if self._process is not None:
            said = _stop_emulator(self._process, self._emulator_folder)
            self.emulator_dropped_bytes = said.get("dropped_bytes", {})
            self.emulator_error = said.get("error")
            self._process = None
        if failure is not None:
            raise failure

    def __enter__(self) -> "Backend":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _devices(cfg: RigConfig, clock: Clock, links: dict[str, Any]) -> dict[str, Any]:
    """The rig's devices over ``links`` (by device name)."""
    devices = {}
    for name, device in cfg.devices.items():
        factory = registry.resolve(registry.PROTOCOLS[device.protocol].device)
        devices[name] = factory(cfg, name, links[name], clock.now_ns)
    return devices


def _shared(cfg: RigConfig, open_link: Callable[[str, str, int], Any]) -> dict[str, Any]:
    """One link per device, or per ``[buses.X]`` shared by its devices: ``open_link(key, transport, baud)``; a link
    that cannot open is a ``DeviceError`` naming the device (or ``buses.X``), the links opened before it closed again
    (not left to the collector: python-can warns of a bus never shut down)."""
    by_bus: dict[str, Any] = {}
    links: dict[str, Any] = {}

    def opened(key: str, what: str, transport: str, rate: int) -> Any:
        try:
            return open_link(key, transport, rate)
        except DeviceError as exc:
            raise DeviceError(f"{what}: {exc}") from None

    try:
        for name, device in cfg.devices.items():
            if device.bus:
                if device.bus not in by_bus:
                    bus = cfg.buses[device.bus]
                    rate = bus.bitrate if bus.transport in registry.CAN_TRANSPORTS else bus.baud
                    by_bus[device.bus] = opened(device.bus, f"buses.{device.bus}", bus.transport, rate)
                shared = by_bus[device.bus]
                links[name] = shared.endpoint() if hasattr(shared, "endpoint") else shared  # a CAN bus: one view per device
            else:
                links[name] = opened(name, name, device.transport, device.baud)
    except BaseException:
        close_links(links)
        raise
    return links


def close_links(links: dict[str, Any]) -> None:
    """Close every link of ``links`` (a shared one once) while an error that stops the start propagates: what a
    close raises then would only hide that error."""
    for link in {id(link): link for link in links.values()}.values():
        try:
            link.close()
        except Exception:  # noqa: BLE001 - the start's own error is the one to report
            pass


def _linked_devices(cfg: RigConfig, clock: Clock, open_link: Callable[[str, str, int], Any]) -> dict[str, Any]:
    """The rig's devices on links from ``_shared(cfg, open_link)``; the links closed if a device cannot be built."""
    links = _shared(cfg, open_link)
    try:
        return _devices(cfg, clock, links)
    except BaseException:
        close_links(links)
        raise


def _bench(cfg: RigConfig, document: dict[str, Any], faults: Sequence[Fault]) -> Backend:
    clock = WallClock()
    ports.check_distinct(cfg)  # before any port opens

    def open_link(key: str, transport: str, baud: int) -> Any:
        return registry.open_transport(transport, ports.port_of(cfg, key), baud)

    where = {name: ports.port_of(cfg, device.bus or name) for name, device in cfg.devices.items()}
    return Backend("bench", clock, _linked_devices(cfg, clock, open_link), _timeouts(cfg), ports=where)


def _lockstep(cfg: RigConfig, document: dict[str, Any], faults: Sequence[Fault]) -> Backend:
    clock = VirtualClock()
    world = SimWorld.from_spec(cfg.plant, 1.0 / cfg.rate_hz)
    emulators = {}
    links = {}
    can_buses: dict[str, LockstepCanBus] = {}
    injected = [f.as_dict() for f in faults]
    for name, device in cfg.devices.items():
        factory = registry.resolve(registry.PROTOCOLS[device.protocol].emulator)
        emulators[name] = faulty.build(factory, cfg, name, world, clock.now_s, injected)
        if device.bus and cfg.buses[device.bus].transport in registry.CAN_TRANSPORTS:
            if device.bus not in can_buses:
                from drivers import canbus  # python-can: imported for a rig with a CAN bus only

                can_buses[device.bus] = canbus.LockstepCanBus(clock, faulty.windows(device.bus, injected, faulty.BUS_KINDS))
            hub = can_buses[device.bus]
            hub.attach(emulators[name])
            links[name] = hub.endpoint()
        else:
            links[name] = LoopbackLink(emulators[name], clock)
    return Backend("lockstep", clock, _devices(cfg, clock, links), _timeouts(cfg), world=world, emulators=emulators)


def _emulated(cfg: RigConfig, document: dict[str, Any], faults: Sequence[Fault]) -> Backend:
    process = spawn_shielded(
        [sys.executable, "-m", "drivers.emulator_process"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert process.stdin is not None and process.stdout is not None
    folder = None
    try:  # whatever stops the start (Ctrl-C while the emulators build included), the process is ended and waited for
        process.stdin.write(json.dumps({"rig": document, "faults": [f.as_dict() for f in faults]}) + "\n")
        process.stdin.flush()
        line = process.stdout.readline()
        if not line:
            process.wait(timeout=5)
            raise DeviceError(f"device emulator process exited with code {process.returncode} before opening its ports")
        table = json.loads(line)
        if "error" in table:  # it could not build the emulators (drivers.emulator_process.main)
            raise DeviceError(f"device emulator process could not start: {table['error']}")
        folder = table["folder"]
        served = {cfg.devices[name].bus or name: (entry["transport"], entry["address"]) for name, entry in table["devices"].items()}
        clock = WallClock()
        devices = _linked_devices(cfg, clock, lambda key, transport, baud: registry.open_transport(*served[key], baud))
    except BaseException:
        _stop_emulator(process, folder)
        raise
    where = {name: served[device.bus or name][1] for name, device in cfg.devices.items()}
    return Backend("emulated", clock, devices, _timeouts(cfg), _process=process, _emulator_folder=folder, ports=where)


def _stop_emulator(process: subprocess.Popen, folder: str | None) -> dict[str, Any]:
    """End the emulator process (it exits at EOF on its stdin; killed after 5 s), remove its address folder,
    which it removes itself unless it died first, and return the record of the last line it printed
    (``drivers.emulator_process``): ``dropped_bytes``, the bytes each device's pty dropped, or the ``error`` it
    stopped on; empty if it died, or was killed, before printing one."""
    end_at_end_of_input(process)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)
    return _last_record(process.stdout.read())  # it has exited: all it printed that the host has not read


def _last_record(printed: str) -> dict[str, Any]:
    """The JSON record of the last whole line the emulator process printed, {} if none."""
    last = printed.splitlines()[-1] if printed.endswith("\n") else ""
    return json.loads(last) if last else {}


def _replay(cfg: RigConfig, document: dict[str, Any], faults: Sequence[Fault]) -> Backend:
    clock = VirtualClock()
    recording = Recording.from_log(logread.read(source_of(document)), list(cfg.devices))
    devices = {name: ReplayDevice(cfg, name, recording, clock) for name in cfg.devices}
    period_ns = round(1e9 / cfg.rate_hz)
    ticks = [round(t / period_ns) for t in recording.cycle_ns.tolist()]
    if ticks and recording.spanned_ticks is not None and recording.spanned_ticks > ticks[-1] + 1:
        ticks.append(recording.spanned_ticks)  # its last ticks skipped too; a longer plan runs on from the first unspanned
    return Backend("replay", clock, devices, _timeouts(cfg), ticks=ticks)


def _timeouts(cfg: RigConfig) -> dict[str, float]:
    return {name: device.timeout_ms for name, device in cfg.devices.items()}


BACKENDS: dict[str, Callable[[RigConfig, dict[str, Any], Sequence[Fault]], Backend]] = {
    "bench": _bench,
    "emulated": _emulated,
    "lockstep": _lockstep,
    "replay": _replay,
}


def _bytes_read(device: Any) -> int | None:
    """The bytes the device's link has read so far (``SerialTransport``, ``UdpTransport``); None for other links."""
    return getattr(getattr(device, "transport", None), "bytes_read", None)


def open_backend(kind: str, cfg: RigConfig, document: dict[str, Any], faults: Sequence[Fault] = ()) -> Backend:
    """Open every device of ``cfg`` on backend ``kind`` (its emulators injecting ``faults``) and handshake with it.

    A handshake that fails is a ``DeviceError`` naming the device and the port it was opened on, and for one that
    went unanswered (``NoReplyError``) whether anything arrived meanwhile (``rig.ports.opening_error``); every device
    is closed again, outputs safe, first.
    """
    if kind not in BACKENDS:
        raise ConfigError("--backend", f"expected one of {list(BACKENDS)}, got {kind!r}")
    backend = BACKENDS[kind](cfg, document, faults)
    try:
        for name, device in backend.devices.items():
            before = _bytes_read(device)
            try:
                device.open()
            except DeviceError as exc:  # what arrived meanwhile tells of a device that did not answer: off, or another
                received = _bytes_read(device) - before if before is not None and isinstance(exc, NoReplyError) else None
                raise DeviceError(ports.opening_error(name, backend.ports.get(name), str(exc), received)) from None
    except BaseException:
        backend.close()
        raise
    return backend
