"""The simulated world advances to arbitrary event times: exact integration, exact fractional delays, event order."""

from __future__ import annotations

import math

import pytest

from drivers.transport import LoopbackLink
from plants.linear import LinearParams, LinearPlant
from plants.simulate import Simulator
from rig.clock import VirtualClock

LAG = LinearPlant(LinearParams(num=[1.0], den=[1.0, 1.0]))  # y' = -y + u


@pytest.mark.parametrize("step_s", [0.01, 0.001])
def test_a_delay_that_is_not_a_whole_number_of_steps_is_simulated_exactly(step_s: float) -> None:
    delay = 0.0123  # 1.23 loop periods at 100 Hz: the old fixed-grid schedule rounded it up to 0.02 s
    sim = Simulator(LAG, step_s, delay_s=delay)
    sim.set_input([1.0], 0.0)
    for t in (0.01, 0.0123, 0.02, 0.05, 1.0):
        sim.advance_to(t)
        expected = 1.0 - math.exp(-(t - delay)) if t > delay else 0.0
        assert sim.output(noisy=False)[0] == pytest.approx(expected, abs=1e-12), t
    assert sim.t == 1.0


class _LagByRK4(LinearPlant):
    """The same lag with no exact form offered, so the simulator integrates it by RK4."""

    def lti(self, u=None):
        return None


def test_rk4_plants_are_integrated_to_the_requested_time_not_a_grid() -> None:
    """RK4 pieces end at each requested time (no rounding to the step), to RK4's accuracy."""
    sim = Simulator(_LagByRK4(LinearParams(num=[1.0], den=[1.0, 1.0])), 0.01)
    sim.set_input([2.0])
    sim.advance_to(0.0037)  # not a multiple of the step
    assert sim.t == pytest.approx(0.0037)
    assert sim.output(noisy=False)[0] == pytest.approx(2.0 * (1.0 - math.exp(-0.0037)), abs=1e-11)
    sim.advance_to(0.0199)
    assert sim.output(noisy=False)[0] == pytest.approx(2.0 * (1.0 - math.exp(-0.0199)), abs=1e-10)


def test_inputs_switch_at_their_own_times_inside_an_interval() -> None:
    sim = Simulator(LAG, 0.1, delay_s=0.031)
    sim.set_input([1.0], 0.0)
    sim.set_input([0.0], 0.050)  # both changes land inside one 0.1-s request: at 0.031 and 0.081
    sim.advance_to(0.1)
    y_off = 1.0 - math.exp(-0.050)
    assert sim.output(noisy=False)[0] == pytest.approx(y_off * math.exp(-(0.1 - 0.081)), abs=1e-12)


class _Ticker:
    """A device side that emits one byte every ``period_s`` and records the virtual time it emitted at."""

    def __init__(self, clock: VirtualClock, period_s: float) -> None:
        self.clock, self.period_s, self.next_s, self.times = clock, period_s, period_s, []

    def feed(self, data: bytes) -> bytes:
        return b""

    def next_event_s(self) -> float | None:
        return self.next_s

    def emit(self) -> bytes:
        self.times.append(self.clock.now_ns())
        self.next_s += self.period_s
        return b"x"


def test_the_virtual_clock_runs_device_events_at_their_own_times_between_ticks() -> None:
    clock = VirtualClock()
    fast, slow = _Ticker(clock, 0.003), _Ticker(clock, 0.007)
    links = [LoopbackLink(fast, clock), LoopbackLink(slow, clock)]
    received = []
    for tick in range(1, 11):  # a 10-ms loop for 100 ms
        clock.sleep_until_ns(tick * 10_000_000)
        received.append([len(link.read(0)) for link in links])
    assert fast.times == [3_000_000 * k for k in range(1, 34)]
    assert slow.times == [round(7_000_000 * k) for k in range(1, 15)]
    assert sum(r[0] for r in received) == 33 and sum(r[1] for r in received) == 14
    assert received[0] == [3, 1]  # 3, 6, 9 ms and 7 ms arrived before the first tick at 10 ms


def test_an_emulator_that_does_not_advance_its_next_event_is_caught_not_looped() -> None:
    clock = VirtualClock()

    class Stuck(_Ticker):
        def emit(self) -> bytes:
            return b""

    LoopbackLink(Stuck(clock, 0.001), clock)
    with pytest.raises(RuntimeError, match="at or before the one it just handled"):
        clock.sleep_until_ns(10_000_000)


@pytest.mark.parametrize("make, message", [
    (lambda: Simulator(LAG, math.nan), "step_s must be a finite number > 0, got nan"),
    (lambda: Simulator(LAG, 0.01, delay_s=-1.0), "delay_s must be a finite number >= 0, got -1.0"),
    (lambda: Simulator(LAG, 0.01, delay_s=math.nan), "delay_s must be a finite number >= 0, got nan"),
    (lambda: Simulator(LAG, 0.01, noise_std=-1.0), "noise_std must be finite and >= 0, got -1.0"),
    (lambda: Simulator(LAG, 0.01).advance_to(math.nan), r"advance_to needs a finite time \[s\], got nan"),
    (lambda: Simulator(LAG, 0.01).advance_to(math.inf), r"advance_to needs a finite time \[s\], got inf"),
])
def test_a_simulator_refuses_settings_and_times_it_cannot_simulate(make, message) -> None:
    """A NaN step passed ``step_s <= 0`` and simulated nothing; a negative delay was taken; ``advance_to(nan)`` did
    nothing without a word and ``advance_to(inf)`` raised ``OverflowError`` (exploratory testing)."""
    with pytest.raises(ValueError, match=f"^{message}$"):
        make()
