"""The run's safety supervisor: DISARMED → ARMED → TRIPPED (latched), one decision per cycle; a plan that ends before
it ever armed is a ``prearm_failed`` run too (``unarmed_end``).

Pure logic: time comes in as a parameter, so every rule is unit-tested with
injected time. Each cycle the session hands it the time, every device's sample
age and alarms, and the latest sensor values; it answers what the outputs do:

- ``safe`` — DISARMED or TRIPPED: every output at its safe value, the
  experiment is not stepped;
- ``hold`` — ARMED but a device's newest sample is older than its ``hold_ms``:
  the outputs keep their last values, the experiment is not stepped;
- ``run`` — the experiment's commands go out (clamped and slew-limited).

Arming: from the start, the pre-arm checks must all pass within
``prearm_timeout_s`` — every device has delivered a sample and it is fresher
than its warning age, every sensor inside its envelope, no device alarm
(e-stop pressed, board watchdog, a silent stream) — else the run trips with
``prearm_failed`` naming every failed check. (A rig file that does not validate
never gets this far.) Armed, the stream-timeout actions are ordered per
device: ``warn_ms`` (an event, once per episode) < ``hold_ms`` < ``stale_ms``
(disarm: trip ``device_stale``). Any alarm trips (``estop``, ``board_watchdog``,
``stream_silent``), and so does a sensor outside its limits or moving faster
than its ``rate_max`` (``envelope_trip``). A trip is latched: nothing but an
explicit ``rearm`` leaves TRIPPED, and ``rearm`` goes to DISARMED, so the
pre-arm checks run again.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from enum import Enum

from drivers.device import Alarm
from rig.safety import Envelope


class State(Enum):
    """Supervisor states."""

    DISARMED = "disarmed"
    ARMED = "armed"
    TRIPPED = "tripped"


@dataclass(frozen=True)
class StreamPolicy:
    """Sample-age thresholds of one device [s], ordered ``warn_s`` < ``hold_s`` < ``stale_s`` (``hold_s`` may be None)."""

    warn_s: float
    hold_s: float | None
    stale_s: float

    @classmethod
    def for_device(cls, stale_s: float, warn_ms: float | None, hold_ms: float | None) -> "StreamPolicy":
        """Defaults: warn at half the age of the first action after it (the hold when there is one, else the
        staleness limit), so the default keeps warn < hold; no hold phase."""
        hold_s = hold_ms / 1000.0 if hold_ms is not None else None
        warn_s = warn_ms / 1000.0 if warn_ms is not None else (hold_s if hold_s is not None and hold_s < stale_s else stale_s) / 2.0
        return cls(min(warn_s, stale_s), hold_s if hold_s is None or hold_s < stale_s else None, stale_s)


@dataclass(frozen=True)
class Trip:
    """Why the supervisor tripped: ``reason`` is the run's ``stop_reason``, ``detail`` its one line."""

    reason: str
    detail: str


@dataclass(frozen=True)
class Decision:
    """This cycle's output action and what to log (``events``: (level, kind, message))."""

    action: str  # safe | hold | run
    events: tuple[tuple[str, str, str], ...] = ()
    trip: Trip | None = None


_RUN = Decision("run")  # the usual cycle's decision (a frozen value: built once)


class Supervisor:
    """See module docstring. ``policies`` by device name; ``envelope`` checks values and rates."""

    def __init__(self, policies: Mapping[str, StreamPolicy], envelope: Envelope, prearm_timeout_s: float) -> None:
        self.policies = dict(policies)
        self.envelope = envelope
        self.prearm_timeout_s = prearm_timeout_s
        self.state = State.DISARMED
        self.trip: Trip | None = None
        self._late: set[str] = set()  # devices past their warning age (one event per episode)
        self._t_disarmed = 0.0
        self.ever_armed = False
        self.pending: list[str] = ["no cycle ran"]  # the pre-arm checks that failed on the latest disarmed cycle

    def prearm_failures(self, ages: Mapping[str, float | None], alarms: Mapping[str, list[Alarm]],
                        sensors: Iterable[tuple[str, float]]) -> list[str]:
        """Every failed pre-arm check, one phrase each (empty: ready to arm)."""
        failed = []
        for name, age in ages.items():
            if age is None:
                failed.append(f"{name}: no sample yet")
            elif age > self.policies[name].warn_s:
                failed.append(f"{name}: newest sample {age * 1e3:.1f} ms old (warn_ms {self.policies[name].warn_s * 1e3:g})")
        for name, device_alarms in alarms.items():
            failed += [f"{name}: {alarm.message}" for alarm in device_alarms]
        return failed + self.envelope.violations(sensors)

    def step(self, t_s: float, ages: Mapping[str, float | None], alarms: Mapping[str, list[Alarm]],
             sensors: Iterable[tuple[str, float]], measured_at: Callable[[str], float] | None = None) -> Decision:
        """The decision for the cycle at ``t_s`` [s] (see module docstring); ``measured_at(channel)`` [s], when
        given, times each value for the rate checks (``Envelope.observe``)."""
        sensors = list(sensors)
        if self.state is State.TRIPPED:
            return Decision("safe")
        if self.state is State.DISARMED:
            failed = self.prearm_failures(ages, alarms, sensors)
            self.envelope.observe(t_s, sensors, measured_at)
            self.pending = failed
            if not failed:
                self.state, self.ever_armed = State.ARMED, True
                return Decision("run", (("info", "armed", f"armed at {t_s:.3f} s: every pre-arm check passed"),))
            if t_s - self._t_disarmed >= self.prearm_timeout_s:
                return self._trip("prearm_failed", f"not armed within {self.prearm_timeout_s:g} s: " + "; ".join(failed))
            return Decision("safe")
        for name, device_alarms in alarms.items():
            if device_alarms:
                alarm = device_alarms[0]
                return self._trip("device_stale" if alarm.kind == "stream_silent" else alarm.kind, f"{name}: {alarm.message}")
        events = []
        action = "run"
        for name, age in ages.items():
            policy = self.policies[name]
            age = math.inf if age is None else age
            if age > policy.stale_s:
                return self._trip("device_stale", f"{name}: no sample for {age * 1e3:.1f} ms (stale_ms {policy.stale_s * 1e3:g})")
            if policy.hold_s is not None and age > policy.hold_s:
                action = "hold"
            if age > policy.warn_s and name not in self._late:
                self._late.add(name)
                events.append(("warning", "stream_late", f"{name}: newest sample {age * 1e3:.1f} ms old (warn_ms {policy.warn_s * 1e3:g})"))
            elif age <= policy.warn_s:
                self._late.discard(name)
        trip = self.envelope.check(sensors, t_s, measured_at)
        if trip is not None:
            return self._trip("envelope_trip", trip.message())
        return Decision(action, tuple(events)) if events or action != "run" else _RUN

    def trip_now(self, reason: str, detail: str) -> Decision:
        """Trip from outside the cycle's checks (a NaN command: "stop")."""
        return self._trip(reason, detail)

    def _trip(self, reason: str, detail: str) -> Decision:
        self.state = State.TRIPPED
        self.trip = Trip(reason, detail)
        return Decision("safe", (("error", reason, detail),), self.trip)

    def disarm(self, t_s: float) -> None:
        """ARMED → DISARMED (outputs safe; arming again needs the pre-arm checks)."""
        if self.state is State.ARMED:
            self.state = State.DISARMED
            self._t_disarmed = t_s

    def rearm(self, t_s: float) -> None:
        """The one way out of TRIPPED: back to DISARMED, pre-arm checks from ``t_s``."""
        if self.state is State.TRIPPED:
            self.state, self.trip = State.DISARMED, None
            self.envelope.reset()
            self._t_disarmed = t_s

    def unarmed_end(self, t_s: float) -> Trip | None:
        """A ``prearm_failed`` trip for a plan that ended at ``t_s`` [s], before ``prearm_timeout_s``, without the
        run ever arming (its experiment never ran: not a completed run); None once it has armed."""
        if self.ever_armed:
            return None
        return Trip("prearm_failed", f"the plan ended at {t_s:.3f} s before the run armed: " + "; ".join(self.pending))
