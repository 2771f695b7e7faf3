"""Benchmark of the emulated transports: sustained message rate, loss and receive latency, across processes.

Prints, per transport, what a host process receives from a device process on
this machine:
- CAN: python-can's ``slcan`` host on a pty, fed by the emulator process's SLCAN
  adapter (``drivers.emulator_process._SlcanPty``) sending ``--can-rate``
  frames/s (default 5 000: 1 Mbit/s carries about 7 400–9 000) for
  ``--can-seconds`` (default 60); each frame carries its send time and a
  sequence number, so loss, reordering and latency are counted exactly;
- serial: the I/O board's request/response round trip over a pty (driver and
  emulator of ``drivers.ioboard``), as fast as it goes; and the host's cost of
  one non-waiting read of a 22-byte frame and of one write, ``SerialTransport``
  (straight to the descriptor) against pyserial's own ``in_waiting``/``read``
  and ``write``, on the same pty, and ours pinned to a CPU with and without
  SCHED_FIFO (on this VM a real-time task's pty write costs about twice a
  normal one's);
- UDP on 127.0.0.1: datagrams of 32 bytes at 1 kHz, one way.
Baselines for CAN: python-can's own slcan reader (one system call per byte) under
rig's non-blocking drain, and ``can.Bus.recv(timeout)`` one frame at a time with a
blocking timeout, the usual script pattern; each with the host's CPU per frame. A reader that falls behind
fills the pty, and the emulator drops what the pty cannot take, as a real tty cuts what its full buffer cannot:
python-can's slcan parser raises ValueError on the cut line (counted, "reads that raised"; ours counts it and
reads on).

Run: ``.venv/bin/python benchmarks/bench_transports.py [--can-seconds 60]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import os
import select
import shutil
import socket
import struct
import tempfile
import time

import can
import numpy as np

from drivers.canbus import SharedBus
from drivers.slcan_bus import BufferedSlcanBus
from drivers.emulator_process import _SlcanPty

STAMP = struct.Struct("<II")  # sequence number, send time [µs mod 2³², CLOCK_MONOTONIC: shared by the processes]


def _now_us() -> int:
    return (time.monotonic_ns() // 1000) & 0xFFFFFFFF


def _latency_us(sent_us: int) -> int:
    return (_now_us() - sent_us) & 0xFFFFFFFF


class _Source:
    """A CAN node that sends ``rate`` stamped frames per second (the device side of the benchmark)."""

    def __init__(self, rate: float) -> None:
        self.period_s, self.next_s, self.seq = 1.0 / rate, time.monotonic(), 0

    def feed(self, frame: can.Message) -> list[can.Message]:
        return []

    def next_event_s(self) -> float:
        return self.next_s

    def emit(self) -> list[can.Message]:
        frames = []
        now = time.monotonic()
        while self.next_s <= now:  # catch up in bursts if the process was descheduled
            frames.append(can.Message(arbitration_id=0x123, is_extended_id=False,
                                      data=STAMP.pack(self.seq & 0xFFFFFFFF, _now_us())))
            self.seq += 1
            self.next_s += self.period_s
        return frames


def _serve_can(address_queue, done, rate: float, seconds: float) -> None:
    folder = tempfile.mkdtemp(prefix="rig-bench-")
    pty = _SlcanPty(os.path.join(folder, "can0"))
    source = _Source(rate)
    pty.emulators.append(source)
    address_queue.put(pty.address)
    end = time.monotonic() + seconds + 2.0
    while time.monotonic() < end and source.seq < rate * seconds:
        wait = max(0.0, source.next_event_s() - time.monotonic())
        ready, _, _ = select.select([pty.master], [], [], min(wait, 0.01))
        if ready:
            try:
                pty.send(pty.host_bytes(os.read(pty.master, 4096)))
            except OSError:
                pass
        if not pty.channel_open:  # the source starts when the host opens the channel (frames before are not reported)
            source.next_s = time.monotonic()
        elif time.monotonic() >= source.next_event_s():
            pty.send(pty.due_output(time.monotonic()))  # what the host's pty cannot take is lost, as on a real adapter
    address_queue.put(source.seq)
    done.wait(30.0)  # the host has stopped reading: closing the pty now cannot hang up on it
    pty.close()
    shutil.rmtree(folder, ignore_errors=True)


def can_run(rate: float, seconds: float, mode: str) -> dict[str, float]:
    """``mode``: ``rig`` (``BufferedSlcanBus`` drained without waiting), ``python-can`` (python-can's own slcan
    reader, drained the same way) or ``naive`` (python-can's reader, ``recv(timeout)`` one frame at a time)."""
    queue: multiprocessing.Queue = multiprocessing.Queue()
    done = multiprocessing.Event()
    server = multiprocessing.Process(target=_serve_can, args=(queue, done, rate, seconds), daemon=True)
    server.start()
    address = queue.get(timeout=10)
    if mode == "rig":
        bus = BufferedSlcanBus(channel=address, sleep_after_open=0, bitrate=1_000_000)
    else:
        bus = can.Bus(interface="slcan", channel=address, sleep_after_open=0, bitrate=1_000_000)
    link = SharedBus(bus, address).endpoint()
    seqs, latencies = [], []
    raised = 0  # reads that raised: python-can's slcan parser fails on a line the full pty cut (a real tty cuts too)
    end = time.monotonic() + seconds + 1.5
    cpu0 = time.process_time()
    try:
        while time.monotonic() < end:
            try:
                if mode == "naive":
                    frame = bus.recv(0.01)
                    frames = [] if frame is None else [frame]
                else:
                    select.select([link.fileno()], [], [], 0.01)
                    frames = link.recv()
            except ValueError:
                raised += 1
                continue
            for frame in frames:
                seq, sent = STAMP.unpack(bytes(frame.data))
                seqs.append(seq)
                latencies.append(_latency_us(sent))
            if len(seqs) >= rate * seconds:
                break
        cpu_s = time.process_time() - cpu0
        sent_total = queue.get(timeout=5)
    finally:
        link.close()
        done.set()
        server.join(timeout=5)
    seq = np.array(seqs)
    lat = np.array(latencies, dtype=float)
    return {
        "sent": sent_total, "received": len(seq), "lost": sent_total - len(set(seqs)),
        "reordered": int(np.sum(np.diff(seq) < 0)) if len(seq) > 1 else 0,
        "rate": len(seq) / seconds, "p50_us": float(np.percentile(lat, 50)), "p99_us": float(np.percentile(lat, 99)),
        "max_us": float(lat.max()), "cpu_us_per_frame": cpu_s / max(1, len(seq)) * 1e6, "raised": raised,
    }


def serial_run(seconds: float) -> dict[str, float]:
    from drivers.transport import wait_readable
    from rig import config
    from rig.backends import open_backend

    cfg, doc = config.load("rigs/helicopter.toml", ["plant.model=linear", "plant.num=[1.0]", "plant.den=[1.0, 1.0]"])
    backend = open_backend("emulated", cfg, doc)
    backend.start()
    board = backend.devices["ioboard"]
    round_trips = []
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            t0 = time.perf_counter_ns()
            board.begin_cycle()
            while not board.poll() and board.awaiting():
                wait_readable([board.transport], 0.05)
            round_trips.append(time.perf_counter_ns() - t0)
            board.write({"motor": 0.0})
    finally:
        backend.close()
    rt = np.array(round_trips) / 1e3
    return {"rate": len(rt) / seconds, "p50_us": float(np.percentile(rt, 50)), "p99_us": float(np.percentile(rt, 99)), "max_us": float(rt.max())}


def serial_calls(n: int = 5000) -> dict[str, float]:
    """µs per call of a non-waiting read (a frame waiting) and of a write: ``SerialTransport`` and pyserial's calls;
    then ``SerialTransport`` again pinned to the last CPU, on the normal scheduler and under SCHED_FIFO (when granted).
    """
    import tty

    from drivers.transport import SerialTransport
    from rig import realtime

    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    frame = bytes(range(22))
    transport = SerialTransport(os.ttyname(slave))
    port = transport._serial  # the pyserial object behind it: the baseline calls the library directly
    rig_calls = (lambda: transport.read(0), transport.write)
    pinned = realtime.RealtimeSettings(cpus=(os.cpu_count() - 1,))
    passes = [("rig", rig_calls, None), ("pyserial", (lambda: port.read(port.in_waiting), port.write), None)] * 2
    passes += [("rig_pinned", rig_calls, pinned), ("rig_fifo", rig_calls, dataclasses.replace(pinned, fifo_priority=80))]
    out: dict[str, float] = {}
    try:
        for name, (read, write), settings in passes:  # rig and pyserial twice, interleaved: the second pass is kept
            with realtime.engaged(settings or realtime.RealtimeSettings()) as granted:
                if settings is not None and settings.fifo_priority and not granted.fifo:
                    continue
                read_ns = write_ns = 0
                for _ in range(n):
                    os.write(master, frame)
                    while not select.select([slave], [], [], 0.1)[0]:
                        pass
                    t0 = time.perf_counter_ns()
                    got = read()
                    t1 = time.perf_counter_ns()
                    write(frame)
                    t2 = time.perf_counter_ns()
                    assert got == frame, got
                    read_ns += t1 - t0
                    write_ns += t2 - t1
                    while len(os.read(master, 4096)) == 4096:
                        pass
            out[f"{name}_read_us"], out[f"{name}_write_us"] = read_ns / n / 1e3, write_ns / n / 1e3
    finally:
        transport.close()
        os.close(slave)
        os.close(master)
    return out


def _send_udp(port: int, rate: float, seconds: float) -> None:
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    period = 1.0 / rate
    t_next = time.monotonic()
    for seq in range(int(rate * seconds)):
        while time.monotonic() < t_next:
            pass
        out.sendto(STAMP.pack(seq, _now_us()).ljust(32, b"\0"), ("127.0.0.1", port))
        t_next += period
    out.close()


def udp_run(rate: float, seconds: float) -> dict[str, float]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sender = multiprocessing.Process(target=_send_udp, args=(sock.getsockname()[1], rate, seconds), daemon=True)
    sender.start()
    seqs, latencies = [], []
    end = time.monotonic() + seconds + 1.0
    sock.settimeout(0.05)
    while time.monotonic() < end and len(seqs) < rate * seconds:
        try:
            data = sock.recv(64)
        except socket.timeout:
            continue
        seq, sent = STAMP.unpack(data[: STAMP.size])
        seqs.append(seq)
        latencies.append(_latency_us(sent))
    sender.join(timeout=5)
    sock.close()
    lat = np.array(latencies, dtype=float)
    return {"sent": int(rate * seconds), "received": len(seqs), "lost": int(rate * seconds) - len(set(seqs)),
            "rate": len(seqs) / seconds, "p50_us": float(np.percentile(lat, 50)), "p99_us": float(np.percentile(lat, 99)), "max_us": float(lat.max())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--can-rate", type=float, default=5000.0, help="CAN frames per second")
    parser.add_argument("--can-seconds", type=float, default=60.0, help="CAN run length [s]")
    parser.add_argument("--seconds", type=float, default=5.0, help="serial and UDP run length [s]")
    args = parser.parse_args()
    for mode, name in (("rig", "rig (buffered reader, non-blocking drain)"), ("python-can", "python-can's reader, same drain"),
                       ("naive", "naive recv(timeout) loop")):
        r = can_run(args.can_rate, args.can_seconds if mode == "rig" else min(args.can_seconds, 10.0), mode)
        print(f"CAN slcan pty, {args.can_rate:g} frames/s, {name}: sent {r['sent']}, received {r['received']}, lost {r['lost']},"
              f" reordered {r['reordered']}, {r['rate']:.0f}/s; latency p50 {r['p50_us']:.0f} µs p99 {r['p99_us']:.0f} µs"
              f" max {r['max_us']:.0f} µs; host CPU {r['cpu_us_per_frame']:.1f} µs/frame; reads that raised {r['raised']}")
    s = serial_run(args.seconds)
    print(f"serial pty, I/O board request/response: {s['rate']:.0f} round trips/s; p50 {s['p50_us']:.0f} µs p99 {s['p99_us']:.0f} µs max {s['max_us']:.0f} µs")
    c = serial_calls()
    print(f"serial pty, host cost per call: read {c['rig_read_us']:.1f} µs (pyserial {c['pyserial_read_us']:.1f} µs, "
          f"{c['pyserial_read_us'] / c['rig_read_us']:.1f}×), write {c['rig_write_us']:.1f} µs "
          f"(pyserial {c['pyserial_write_us']:.1f} µs, {c['pyserial_write_us'] / c['rig_write_us']:.1f}×); pinned, write "
          f"{c['rig_pinned_write_us']:.1f} µs" + (f", under SCHED_FIFO {c['rig_fifo_write_us']:.1f} µs" if "rig_fifo_write_us" in c else ""))
    u = udp_run(1000.0, args.seconds)
    print(f"UDP 127.0.0.1, 1000 datagrams/s: received {u['received']} of {u['sent']}, lost {u['lost']}; latency p50 {u['p50_us']:.0f} µs"
          f" p99 {u['p99_us']:.0f} µs max {u['max_us']:.0f} µs")


if __name__ == "__main__":
    main()
