"""Every injected fault against every experiment, in lockstep: safe outputs, the fault seen, a readable log.

Each cell runs the experiment of its seed's rig with one fault on one device
from 0.5 s for 0.3 s, and ends the run at 1.5 s at the latest (a wrapper that
calls ``control.finish``; the experiment's own code runs unchanged). From the
log and the simulated world, per cell:

- no exception escapes, and the log is finalized and readable;
- every command written, on every cycle, lies inside its ``[limits]``;
- after the run every plant input is at its channel's safe value;
- the fault was seen: the run stopped — the device stale, named, within the
  bound (its staleness limit plus two loop periods after the fault began), or
  the envelope tripped on what damaged data did to the controller — or the
  device's health counted the damage;
- a dropout always stops the run (``device_stale``).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rig import config, logread, session
from rig.commands.run import build_experiment
from rig.faults import Fault
from rig.session import field_name
from tests.conftest import HELICOPTER, ROOT

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
EXPERIMENTS = {
    "sweep": HELICOPTER, "staircase": HELICOPTER, "delay": HELICOPTER, "landing": HELICOPTER,
    "hold": GIMBAL_QUAD, "disturbance": GIMBAL_QUAD,
}
FAULTS = ("dropout", "corrupt", "garbage")
AT_S, DURATION_S, END_S = 0.5, 0.3, 1.5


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


def cells():
    for name, rig in EXPERIMENTS.items():
        devices = config.read_document(rig)["devices"]
        for device, kind in itertools.product(devices, FAULTS):
            yield pytest.param(name, rig, device, kind, id=f"{name}-{device}-{kind}")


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
    log = logread.read(out)
    assert log.finalized and not log.damaged
    commands = log.channel("/commands")
    for spec in cfg.exports():
        if spec.direction == "command" and spec.name in cfg.limits:
            written = commands.column(field_name(spec.name, spec.unit))
            limit = cfg.limits[spec.name]
            assert np.all((written >= limit.min) & (written <= limit.max)), spec.name
    world = captured["backend"].world
    world.advance_to(summary.duration_s + 0.1)  # past every input delay (the ESCs' 4 ms) after the closing command
    safe = {s.name: s.safe for s in cfg.exports() if s.direction == "command"}
    held = dict(zip([s.name for s in world.plant.inputs], world.sim._u))
    assert {name: held[name] for name in safe} == safe  # every output safe after the run
    period = 1.0 / cfg.rate_hz
    stale_s = captured["devices"][device].stale_s
    if summary.stop_reason == "device_stale":
        assert summary.stop_detail.startswith(f"{device}:"), summary.stop_detail
        # A dropout silences the device at once; damaged bytes may still let a sample through now and then.
        last_possible = AT_S + (0.0 if kind == "dropout" else DURATION_S)
        assert AT_S < summary.duration_s <= last_possible + stale_s + 2 * period + 1e-9
    elif summary.stop_reason != "completed":
        assert summary.stop_reason == "envelope_trip" and AT_S < summary.duration_s, summary.stop_detail
    else:
        health = summary.device_stats[device]
        assert health["crc_errors"] + health["parse_errors"] + health["skipped_bytes"] + health["timeouts"] > 0
    if kind == "dropout":
        assert summary.stop_reason == "device_stale"
