"""Every injected fault against every experiment, in lockstep: safe outputs, the fault seen, a readable log.

Each cell runs the experiment of its seed's rig with one fault on one device
from 0.5 s for 0.3 s, and ends the run at 1.5 s at the latest (a wrapper that
calls ``control.finish``; the experiment's own code runs unchanged). From the
log and the simulated world, per cell:

- no exception escapes, and the log is finalized and readable;
- every command written, on every cycle, lies inside its ``[limits]``;
- after the run (and one more second of the devices' own fail-safes: the
  board watchdog, the ESCs' command timeout — a bus that is off cannot carry
  the host's closing command) every plant input is at its channel's safe value;
- the fault was seen: the run stopped — the device stale, named, within the
  bound (its staleness limit plus two loop periods after the fault began), or
  the envelope tripped on what damaged data did to the controller — or the
  device's health counted the damage;
- a dropout always stops the run (``device_stale``).
"""

from __future__ import annotations

import numpy as np
import pytest

from rig import config, logread, session
from rig.commands.run import build_experiment
from rig.errors import ConfigError
from rig.faults import KINDS, Fault, parse
from rig.session import field_name
from tests.conftest import HELICOPTER, ROOT, stall_tolerant

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
DRONECAN = ROOT / "rigs" / "gimbal-quad-dronecan.toml"
MAVLINK = ROOT / "rigs" / "gimbal-quad-mavlink.toml"
EXPERIMENTS = [
    ("sweep", HELICOPTER), ("staircase", HELICOPTER), ("delay", HELICOPTER), ("landing", HELICOPTER),
    ("hold", GIMBAL_QUAD), ("disturbance", GIMBAL_QUAD), ("hold", DRONECAN), ("hold", MAVLINK),
]
AT_S, DURATION_S, END_S = 0.5, 0.3, 1.5
# Faults no host can tell from the real thing, with why; the invariants still hold for them.
UNDETECTABLE = {  # (protocol or device, kind) → why
    ("razor", "reorder"): "the Razor's frames carry no sequence number or timestamp",
    ("razor", "spikes"): "in-range spikes on a checksum-less stream look like motion",
    ("mavlink_fc", "spikes"): "in-range spikes in a well-formed HIGHRES_IMU look like motion",
    ("canopen_encoder", "stuck"): "a repeated position PDO looks like a still joint (PDOs have no sequence number)",
    ("canopen_encoder", "reorder"): "a position PDO has no sequence number",
    ("enc_yaw", "spikes"): "yaw turns freely: it has no limits, so no rate check",
    ("dronecan_esc", "stuck"): "a repeated ESC Status only repeats plausible telemetry",
    ("dronecan_esc", "spikes"): "ESC telemetry is not checked against the plant",
    ("dronecan_esc", "reorder"): "Status frames of four nodes interleave anyway",
}


class EndsAt:
    """``experiment`` as it is, finishing the run at ``END_S``."""

    def __init__(self, experiment) -> None:
        self._experiment = experiment

    def __getattr__(self, name: str):
        return getattr(self._experiment, name)

    def bind(self, control) -> None:
        self._control = control
        self._experiment.bind(control)

    def step(self, t_s, sensors):
        out = self._experiment.step(t_s, sensors)
        if t_s >= END_S:
            self._control.finish("fault-matrix window over")
        return out


def checked_log(cfg, out) -> logread.Log:
    """The cell's log, asserted finalized and undamaged, every written command inside its limits on every cycle."""
    log = logread.read(out)
    assert log.finalized and not log.damaged
    commands = log.channel("/commands")
    for spec in cfg.exports():
        if spec.direction == "command" and spec.name in cfg.limits:
            written = commands.column(field_name(spec.name, spec.unit))
            limit = cfg.limits[spec.name]
            assert np.all((written >= limit.min) & (written <= limit.max)), spec.name
    return log


def let_devices_run(backend, until_s: float) -> None:
    """Advance the (closed) lockstep backend's clock to ``until_s`` [s], every emulator handling its own due events."""
    clock = backend.clock
    clock.sleep_until_ns(round(until_s * 1e9))
    for emulator in backend.emulators.values():
        while (t := emulator.next_event_s()) is not None and t <= until_s:
            emulator.emit()
    backend.world.advance_to(until_s)


def applicable(cfg, kind: str) -> list[str]:
    """The devices (or buses) of ``cfg`` that fault ``kind`` can hit in lockstep: what ``rig run --fault`` accepts."""
    accepted = []
    for target in (*cfg.devices, *cfg.buses):
        try:
            parse(f"{target}.{kind}@{AT_S}:{DURATION_S}", cfg, "lockstep", END_S)
        except ConfigError:
            continue
        accepted.append(target)
    return accepted


def cells():
    for name, rig in EXPERIMENTS:
        cfg, _ = config.load(rig)
        for kind in KINDS:
            for device in applicable(cfg, kind):
                yield pytest.param(name, rig, device, kind, id=f"{name}-{rig.stem}-{device}-{kind}")


@pytest.mark.parametrize(("experiment", "rig", "device", "kind"), list(cells()))
def test_fault_matrix_cell(tmp_path, monkeypatch, experiment, rig, device, kind) -> None:
    cfg, doc = config.load(rig, ["plant.disturbances.load.mass_kg=0.02"] if experiment == "disturbance" else [])
    captured = {}
    original = session.open_backend

    def keep(*args, **kwargs):
        captured["backend"] = original(*args, **kwargs)
        captured["devices"] = dict(captured["backend"].devices)
        return captured["backend"]

    monkeypatch.setattr(session, "open_backend", keep)
    out = tmp_path / "cell.mcap"
    summary = session.run(cfg, doc, EndsAt(build_experiment(experiment, cfg)), "lockstep", str(out),
                          faults=[Fault(device, kind, AT_S, DURATION_S)])
    log = checked_log(cfg, out)
    backend = captured["backend"]
    let_devices_run(backend, summary.duration_s + 1.0)
    world = backend.world
    safe = {s.name: s.safe for s in cfg.exports() if s.direction == "command"}
    held = dict(zip([s.name for s in world.plant.inputs], world.sim._u))
    assert {name: held[name] for name in safe} == safe  # every output safe after the run
    period = 1.0 / cfg.rate_hz
    stale_s = max(captured["devices"][d].stale_s for d in captured["devices"] if d == device or cfg.devices[d].bus == device)
    protocol = cfg.devices[device].protocol if device in cfg.devices else "bus"
    if (protocol, kind) in UNDETECTABLE or (device, kind) in UNDETECTABLE:
        return  # the invariants above hold; there is nothing to see (the reason is in UNDETECTABLE)
    named = [r for _, r in log.channel("/events").messages if r["message"].startswith(f"{device}:") and r["level"] != "info"]
    on_bus = [d for d, table in cfg.devices.items() if table.bus == device]
    if summary.stop_reason == "device_stale":
        assert summary.stop_detail.split(":")[0] in (device, *on_bus), summary.stop_detail
        # A dropout silences the device at once; damaged bytes may still let a sample through now and then.
        last_possible = AT_S + (0.0 if kind == "dropout" else DURATION_S)
        assert AT_S < summary.duration_s <= last_possible + stale_s + 2 * period + 1e-9
    elif summary.stop_reason != "completed":
        assert summary.stop_reason in ("envelope_trip", "board_watchdog") and AT_S < summary.duration_s, summary.stop_detail
    elif not named:
        counted = 0
        for name in on_bus or [device]:
            health = summary.device_stats[name]
            counted += sum(health[k] for k in ("crc_errors", "parse_errors", "skipped_bytes", "timeouts", "stale", "out_of_order"))
            counted += sum(v for k, v in health["extra"].items() if k.startswith("bus_") or k in ("implausible", "non_finite"))
        assert counted > 0, "the fault left no trace: no stop, no event, no counter"
    if kind == "dropout":
        assert summary.stop_reason == "device_stale"


def emulated_cells():
    """The faults only real time has — a pulled USB cable, a stalled host loop — against every experiment."""
    for name, rig in EXPERIMENTS[:6]:
        board = next(d for d, t in config.read_document(rig)["devices"].items() if t["protocol"] == "ioboard")
        yield pytest.param(name, rig, board, "unplug", id=f"{name}-{rig.stem}-{board}-unplug")
        yield pytest.param(name, rig, "loop", "stall", id=f"{name}-{rig.stem}-loop-stall")


@pytest.mark.parametrize(("experiment", "rig", "device", "kind"), list(emulated_cells()))
def test_fault_matrix_emulated_cell(tmp_path, experiment, rig, device, kind) -> None:
    """As the lockstep cells, from the log alone (the plant lives in the emulator process): no exception, a
    finalized log, commands inside their limits on every cycle, and the fault seen — the unplugged board's
    ``link_lost`` event, or the stall stopping the run (``loop_stall``, the host watchdog's limit 100 ms)."""
    sets = ["plant.disturbances.load.mass_kg=0.02"] if experiment == "disturbance" else []
    sets += [a for a in stall_tolerant(rig) if a != "--set"] + ["safety.loop_stall_ms=100"]
    cfg, doc = config.load(rig, sets)
    out = tmp_path / "cell.mcap"
    summary = session.run(cfg, doc, EndsAt(build_experiment(experiment, cfg)), "emulated", str(out),
                          faults=[Fault(device, kind, AT_S, DURATION_S)])
    log = checked_log(cfg, out)
    kinds = [r["kind"] for _, r in log.channel("/events").messages]
    if kind == "unplug":
        assert "link_lost" in kinds and summary.stop_reason in ("completed", "device_stale")
    else:
        assert summary.stop_reason == "loop_stall" and "loop_stall" in kinds

