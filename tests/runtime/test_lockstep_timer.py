"""``drivers.emulation.LockstepTimer``: an emulator's self-timed output at exactly its latest due time on the virtual clock.

The emulator here is a watchdog written for the test (each ``kick`` pushes its expiry back), so every case is one
the timer must get right on its own: pushed back every millisecond, moved earlier, cancelled, periodic.
"""

from __future__ import annotations

from drivers.emulation import LockstepTimer
from rig.clock import VirtualClock

MS = 1_000_000


class Watchdog:
    """Expires ``timeout_s`` after the last kick; ``emit`` records when it ran; ``period_s`` makes it periodic."""

    def __init__(self, clock: VirtualClock, timeout_s: float, period_s: float | None = None) -> None:
        self.clock, self.timeout_s, self.period_s = clock, timeout_s, period_s
        self.due: float | None = None
        self.expired: list[int] = []

    def kick(self, timeout_s: float | None = None) -> None:
        self.due = self.clock.now_s() + (self.timeout_s if timeout_s is None else timeout_s)

    def next_event_s(self) -> float | None:
        return self.due

    def emit(self) -> bytes:
        self.expired.append(self.clock.now_ns())
        self.due = None if self.period_s is None else self.clock.now_s() + self.period_s
        return b"x"


def test_a_watchdog_pushed_back_every_cycle_expires_once_at_its_last_due_time_with_one_queue_entry_per_period():
    clock = VirtualClock()
    dog = Watchdog(clock, 0.1)
    delivered = bytearray()
    dog.kick()
    timer = LockstepTimer(dog, clock, delivered.extend)
    for k in range(1, 251):  # commands at 1 kHz for 250 ms, then silence
        clock.sleep_until_ns(k * MS)
        dog.kick()
        timer.reschedule()
        assert len(clock._queue) <= 1  # the entry is re-armed when it comes due, not pushed per command
    clock.sleep_until_ns(500 * MS)
    assert dog.expired == [350 * MS] and delivered == b"x"  # 100 ms after the last kick, exactly, once


def test_an_event_moved_earlier_fires_at_the_earlier_time_and_a_cancelled_one_never():
    clock = VirtualClock()
    dog = Watchdog(clock, 0.1)
    dog.kick()
    timer = LockstepTimer(dog, clock, lambda data: None)
    clock.sleep_until_ns(10 * MS)
    dog.kick(0.005)  # due at 15 ms, before the armed 100 ms
    timer.reschedule()
    clock.sleep_until_ns(200 * MS)
    assert dog.expired == [15 * MS]
    dog.kick()  # due at 300 ms
    timer.reschedule()
    clock.sleep_until_ns(250 * MS)
    dog.due = None  # disarmed before it came due
    timer.reschedule()
    clock.sleep_until_ns(400 * MS)
    dog.kick()  # armed again: due at 500 ms
    timer.reschedule()
    clock.sleep_until_ns(600 * MS)
    assert dog.expired == [15 * MS, 500 * MS]


def test_a_periodic_emitter_runs_at_every_period():
    clock = VirtualClock()
    imu = Watchdog(clock, 0.01, period_s=0.01)
    imu.kick()
    LockstepTimer(imu, clock, lambda data: None)
    clock.sleep_until_ns(55 * MS)
    assert imu.expired == [10 * MS, 20 * MS, 30 * MS, 40 * MS, 50 * MS]
