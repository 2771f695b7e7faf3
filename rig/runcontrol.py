"""The runtime's side of ``experiments.base.RunControl``: early end, abort, events, re-plans, operator prompts.

An experiment calls these from ``step``; the cycle reads ``stop`` after the
step and drains ``events`` into the log. On the bench an operator prompt is
printed and confirmed by a line on the operator's input (Enter), read by a
daemon thread so the loop keeps its rate meanwhile; the confirmation time is
logged as an ``operator_confirmed`` event. In simulation (lockstep, emulated)
the step is the simulated plant's, so a prompt is confirmed at once and logged
as such.
"""

from __future__ import annotations

import collections
import json
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO


@dataclass
class OperatorPrompt:
    """One operator step; ``t_confirmed_s`` [s since run start] once confirmed."""

    message: str
    confirmed: bool = False
    t_confirmed_s: float | None = None


class Control:
    """``RunControl`` for one run; ``now_s`` is the run clock [s since start]."""

    def __init__(self, backend: str, rate_hz: float, now_s: Callable[[], float], operator: IO[str] | None = None) -> None:
        self.backend = backend
        self.rate_hz = rate_hz
        self._now_s = now_s
        self._operator = operator if operator is not None else (sys.stdin if backend == "bench" else None)
        self.stop: tuple[str, str] | None = None  # (stop_reason, detail) asked for by the experiment
        self.events: collections.deque[tuple[float, str, str, str]] = collections.deque()  # (t_s, level, kind, message)
        self.last_cycle_io_s: tuple[float, float] | None = None  # previous cycle: (newest sample received, last write returned) [s]

    def event(self, level: str, kind: str, message: str) -> None:
        """Log an event row at the current time."""
        self.events.append((self._now_s(), level, kind, message))

    def finish(self, detail: str) -> None:
        """End after this cycle as ``completed``."""
        if self.stop is None:
            self.stop = ("completed", detail)
            self.event("info", "finish", f"experiment ended early: {detail}")

    def abort(self, detail: str) -> None:
        """End after this cycle as ``aborted`` (outputs safe)."""
        if self.stop is None or self.stop[0] == "completed":
            self.stop = ("aborted", detail)
            self.event("error", "abort", f"experiment aborted: {detail}")

    def replan(self, plan: dict) -> None:
        """Log the new plan as JSON in a ``replan`` event."""
        self.event("info", "replan", json.dumps(plan, sort_keys=True, allow_nan=False))

    def prompt(self, message: str) -> OperatorPrompt:
        """Ask the operator (bench) or confirm at once (simulation); either way logged."""
        prompt = OperatorPrompt(message)
        self.event("info", "operator_prompt", message)
        if self._operator is None:
            prompt.confirmed, prompt.t_confirmed_s = True, self._now_s()
            self.event("info", "operator_confirmed", f"{message} (simulation: the plant does it; confirmed at once)")
            return prompt
        print(f"OPERATOR: {message} — press Enter when done", file=sys.stderr, flush=True)
        threading.Thread(target=self._await_operator, args=(prompt,), daemon=True, name="operator-prompt").start()
        return prompt

    def _await_operator(self, prompt: OperatorPrompt) -> None:
        line = self._operator.readline()
        if not line:  # operator input closed: the step cannot be confirmed
            self.abort(f"operator input closed before confirming {prompt.message!r}")
            return
        prompt.t_confirmed_s = self._now_s()
        self.event("info", "operator_confirmed", f"{prompt.message} (confirmed by the operator)")
        prompt.confirmed = True
