"""A bench run names each serial link whose USB-serial adapter holds received bytes longer than 1 ms (an FTDI
adapter's ``latency_timer``, 16 ms by default: 8 periods of the gimbal's 500-Hz loop), on stderr and as a warning in
the log, with the command that sets it to 1 ms.

The kernel's folder of USB-serial ttys (``rig.ports.USB_SERIAL_SYSFS``) is a folder of the test's here, holding a
``latency_timer`` file for a tty as ``ftdi_sio`` does; the ports are real ptys served by ``rig emulate``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from rig import config, logread, ports
from tests.conftest import ROOT, bench_ports, emulators_served, run_cli, stall_tolerant

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"


def adapter(sysfs: Path, tty: str, timer: str) -> None:
    """Give tty ``tty`` (a name such as ``ttyUSB3``) a latency timer file holding ``timer``, as ``ftdi_sio`` does."""
    (sysfs / tty).mkdir(parents=True)
    (sysfs / tty / "latency_timer").write_text(timer)


def test_a_slow_adapter_behind_a_by_id_symlink_is_named_with_its_key_timer_and_fix(tmp_path, monkeypatch) -> None:
    sysfs, dev = tmp_path / "sys", tmp_path / "dev"
    (dev / "serial" / "by-id").mkdir(parents=True)
    (dev / "ttyUSB3").touch()
    (dev / "ttyACM0").touch()  # the Arduino Mega's CDC-ACM port: no latency timer
    by_id = dev / "serial" / "by-id" / "usb-FTDI_FT232R_USB_UART_A50285BI-if00-port0"
    by_id.symlink_to("../../ttyUSB3")
    adapter(sysfs, "ttyUSB3", "16\n")
    monkeypatch.setattr(ports, "USB_SERIAL_SYSFS", str(sysfs))
    cfg, _ = config.load(GIMBAL_QUAD, [f"devices.imu.port={by_id}", f"devices.ioboard.port={dev / 'ttyACM0'}"])
    assert ports.latency_timer_ms(str(by_id)) == 16 and ports.latency_timer_ms(str(dev / "ttyACM0")) is None
    assert ports.latency_timer_warnings(cfg) == [
        f"devices.imu.port {by_id}: its USB-serial adapter holds received bytes up to 16 ms (latency_timer; the loop's "
        f"period is 2 ms): set it to 1 ms with `echo 1 | sudo tee {sysfs / 'ttyUSB3' / 'latency_timer'}` "
        "(README, running on the bench)"]
    (sysfs / "ttyUSB3" / "latency_timer").write_text("1\n")  # set as the line says: nothing to say
    assert ports.latency_timer_warnings(cfg) == []
    (sysfs / "ttyUSB3" / "latency_timer").write_text("not a number\n")
    assert ports.latency_timer_ms(str(by_id)) is None and ports.latency_timer_warnings(cfg) == []


def test_a_bench_run_says_it_on_stderr_and_logs_it_as_a_warning(tmp_path, capsys, monkeypatch) -> None:
    """Against ``rig emulate``'s ptys: the IMU's tty is given a 16-ms timer, the board's 1 ms (no line for it)."""
    with emulators_served(GIMBAL_QUAD) as table:
        sysfs = tmp_path / "sys"
        for name, timer in (("imu", "16"), ("ioboard", "1")):
            adapter(sysfs, os.path.basename(os.path.realpath(table["devices"][name]["address"])), timer)
        monkeypatch.setattr(ports, "USB_SERIAL_SYSFS", str(sysfs))
        out = tmp_path / "bench.mcap"
        code, stdout, err = run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--backend", "bench", "--out", out, "--json",
                                    "--set", "experiment.hold.duration_s=0.5", *stall_tolerant(GIMBAL_QUAD), *bench_ports(table))
    assert code == 0 and json.loads(stdout)["stop_reason"] == "completed", err
    said = [line for line in err.splitlines() if "latency_timer" in line]
    imu = table["devices"]["imu"]["address"]
    assert len(said) == 1 and said[0].startswith(f"rig: devices.imu.port {imu}: ") and " 16 ms " in said[0]
    warnings = [r for _, r in logread.read(out).channel("/events").messages if r["kind"] == "usb_latency_timer"]
    assert [(w["level"], w["message"]) for w in warnings] == [("warning", said[0].removeprefix("rig: "))]
