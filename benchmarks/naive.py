"""The naive baseline the loop benchmarks compare against: device I/O paced by ``time.sleep(period)``.

This is the pattern of seed 002's Raspberry-Pi scripts: do the cycle's work,
then sleep one period. The work's own duration is never subtracted, so the
schedule drifts and every OS wake-up delay adds jitter.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np

from drivers.transport import wait_readable
from rig.backends import Backend


def naive_sleep_loop(backend: Backend, rate_hz: float, seconds: float, commands: Mapping[str, float]) -> np.ndarray:
    """Poll every device (waiting for polled replies), write ``commands``, sleep a period; |start errors| [ns]."""
    backend.start()
    period = 1.0 / rate_hz
    errors = []
    t0 = time.monotonic()
    for k in range(int(seconds * rate_hz)):
        errors.append((time.monotonic() - t0 - k * period) * 1e9)
        for device in backend.devices.values():
            device.begin_cycle()
            while not device.poll() and device.awaiting():
                wait_readable([device.transport], 0.05)
            device.write(commands)
        time.sleep(period)
    return np.abs(np.array(errors))
