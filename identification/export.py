"""Export a fitted model: rig-file ``[plant]`` TOML block, MATLAB .mat, python-control.

The ``[plant]`` block uses the keys of the simulator's generic linear plant
(``plants.linear.LinearParams`` plus the registry's ``delay_s``): ``model``,
``num``, ``den`` (descending powers of s) and ``delay_s`` [s]. How ``rig identify``
judged the fit (``FitVerdict``: unstable or not, scored or not) goes into the .mat,
and into the plant file beside ``[plant]`` as its ``[identification]`` table: the
plant registry never sees it, ``--plant`` checks it (an unstable fit loads with a
warning).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.io import savemat

from identification.model import TfModel, unstable_text
from identification.tffit import TfFit
from rig.errors import ConfigError


@dataclass(frozen=True)
class FitVerdict:
    """How ``rig identify`` judged a fit: the ``[identification]`` table of its ``--plant-out`` file.

    ``unstable``: a pole's mode grows more than e-fold over the ``record_s`` the fit came from (real part above
    ``1/record_s``; ``TfModel.unstable_poles``), each such pole ``[re, im]`` in ``unstable_poles_rad_s``. An unstable
    fit is never simulated on the record, so it has no ``fit_percent`` (not scored).
    """

    unstable: bool
    unstable_poles_rad_s: tuple[tuple[float, float], ...] = field(metadata={"doc": "[re, im] of each unstable pole [rad/s]"})
    record_s: float = field(metadata={"gt": 0.0, "doc": "span of the record [s]"})
    fit_percent: float | None = field(default=None, metadata={"doc": "NRMSE fit [%] of the model simulated on the record; none if not scored"})

    def validate(self) -> None:
        """``unstable`` says whether ``unstable_poles_rad_s`` lists a pole (a hand-edited file may not)."""
        if self.unstable != bool(self.unstable_poles_rad_s):
            raise ConfigError("unstable", f"is {str(self.unstable).lower()}, but unstable_poles_rad_s has {len(self.unstable_poles_rad_s)} entries")

    @classmethod
    def of(cls, unstable_poles: tuple[complex, ...], record_s: float, fit_percent: float | None) -> "FitVerdict":
        """The verdict on a fit with ``unstable_poles`` [rad/s] over ``record_s`` [s], scored ``fit_percent`` (None: not)."""
        return cls(bool(unstable_poles), tuple((p.real, p.imag) for p in unstable_poles), record_s, fit_percent)

    @property
    def poles(self) -> tuple[complex, ...]:
        """The unstable poles [rad/s]."""
        return tuple(complex(re, im) for re, im in self.unstable_poles_rad_s)

    def unstable_note(self) -> str:
        """``pole at +0.195 rad/s grows more than e-fold over the 613.4-s record`` (``unstable_text``)."""
        return unstable_text(self.poles, self.record_s)


def plant_file(model: TfModel | TfFit, verdict: FitVerdict, comment: str, **signals: str) -> str:
    """A ``rig identify --plant-out`` file: the one-line ``comment`` (what made it), for an unstable fit comment lines
    saying so, the ``[plant]`` table (``plant_toml`` of ``model`` and the ``signals``' names and units) and the
    ``[identification]`` table of ``verdict`` (no ``fit_percent`` for a fit not scored)."""
    lines = [f"# {comment}"]
    if verdict.unstable:
        lines += [f"# UNSTABLE FIT, NOT SCORED: its {verdict.unstable_note()}",
                  "# (real part above 1/duration), so rig identify never simulated it for a fit %. It kept the fit because the",
                  "# sweep's loop held the plant, which may itself be unstable (if it is not, fit fewer poles with --order)."]
    lines += [plant_toml(model, **signals),
              "[identification]  # how rig identify judged the fit in [plant]; --plant warns of an unstable one",
              f"unstable = {'true' if verdict.unstable else 'false'}",
              f"unstable_poles_rad_s = [{', '.join(f'[{re!r}, {im!r}]' for re, im in verdict.unstable_poles_rad_s)}]  # [re, im]",
              f"record_s = {float(verdict.record_s)!r}",
              f"fit_percent = {float(verdict.fit_percent)!r}" if verdict.fit_percent is not None else "# no fit_percent: not scored"]
    return "\n".join(lines) + "\n"


def _model(model: TfModel | TfFit) -> TfModel:
    return model.model if isinstance(model, TfFit) else model


def _toml_floats(values: tuple[float, ...]) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def _toml_string(value: str) -> str:
    return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'


def plant_toml(
    model: TfModel | TfFit,
    *,
    input: str = "u",
    output: str = "y",
    input_unit: str = "V",
    output_unit: str = "rad",
    table: str = "plant",
) -> str:
    """The ``[plant]`` table (``model = "linear"``, ``num``, ``den``, ``delay_s``, signal names/units) as TOML text.

    Floats are written with full precision (``repr``), so loading the block
    gives back exactly the fitted coefficients.
    """
    m = _model(model)
    lines = [
        f"[{table}]",
        'model = "linear"',
        f"num = {_toml_floats(m.num)}",
        f"den = {_toml_floats(m.den)}",
        f"delay_s = {float(m.delay_s)!r}",
        f"input = {_toml_string(input)}",
        f"output = {_toml_string(output)}",
        f"input_unit = {_toml_string(input_unit)}",
        f"output_unit = {_toml_string(output_unit)}",
    ]
    return "\n".join(lines) + "\n"


def mat_dict(model: TfModel | TfFit, verdict: FitVerdict | None = None) -> dict[str, Any]:
    """MATLAB variables: ``num``, ``den`` (row vectors), ``delay_s``; for a fit also the standard errors, covariance and
    ``frf_fit_percent`` (the fit to the FRF points); with a ``verdict`` also ``fit_percent`` (the time-domain fit of
    the model simulated on the record, as ``rig identify`` reports and the plant file's ``[identification]`` holds it;
    NaN for a fit not scored: an unstable one), ``unstable`` (logical), ``unstable_poles_rad_s`` (complex column, as
    ``pole`` gives; empty if none) and ``record_s``. The names are those of ``rig identify --json``'s ``model``.

    In MATLAB: ``G = tf(num, den, 'InputDelay', delay_s)``.
    """
    m = _model(model)
    out: dict[str, Any] = {"num": np.array([m.num]), "den": np.array([m.den]), "delay_s": m.delay_s}
    if isinstance(model, TfFit):
        out.update(
            num_std=np.array([model.num_std]),
            den_std=np.array([model.den_std]),
            delay_std_s=model.delay_std_s,
            covariance=model.covariance,
            frf_fit_percent=model.fit_percent,
        )
    if verdict is not None:
        out.update(fit_percent=np.nan if verdict.fit_percent is None else verdict.fit_percent, unstable=verdict.unstable,
                   unstable_poles_rad_s=np.array(verdict.poles, dtype=complex).reshape(-1, 1), record_s=verdict.record_s)
    return out


def save_mat(model: TfModel | TfFit, path: str | Path, verdict: FitVerdict | None = None) -> None:
    """Write ``mat_dict(model, verdict)`` to the MATLAB file ``path`` (scipy.io.savemat)."""
    savemat(str(path), mat_dict(model, verdict))


NEGLIGIBLE_DELAY_S = 1e-9  # a delay below 1 ns is none: its Padé poles would sit beyond 1e9 rad/s


def to_control(model: TfModel | TfFit, *, pade_order: int | None = 5) -> Any:
    """A python-control ``TransferFunction``; the delay becomes a Padé approximant of ``pade_order``.

    ``pade_order=None`` drops the delay (returns the rational part only), and so does a delay below
    ``NEGLIGIBLE_DELAY_S`` (a fit that sat on its bound 0 returns 2e-28 s: its approximant had coefficients up to
    1e142 and poles at −3e28 rad/s, useless for pole placement or ``feedback``).
    Needs the optional ``control`` package; raises ``ImportError`` naming it.
    """
    try:
        control = importlib.import_module("control")
    except ImportError as exc:  # optional dependency
        raise ImportError("to_control needs the optional package 'control' (pip install control)") from exc
    m = _model(model)
    g = control.tf(list(m.num), list(m.den))
    if pade_order is None or m.delay_s < NEGLIGIBLE_DELAY_S:
        return g
    if pade_order < 1:
        raise ValueError("pade_order must be a positive integer or None")
    num, den = control.pade(m.delay_s, pade_order)
    return g * control.tf(num, den)
