"""Every numeric key of every shipped rig file, set to NaN, ±inf, 0, negative or huge: a clean load or one line.

The rig-file loader (``rig.config``) plus the typed loaders of the
``[experiment.*]`` tables that have one (``sweep`` via ``rig run``'s
``build_experiment``, ``imu`` and ``estimators`` via ``rig estimators``) must
either accept a value or raise a one-line ``ConfigError`` naming a key — never
another exception. Non-finite values must be refused naming the very key that
holds them, except where a field opts out with ``"finite": False``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controllers.estimators.bench import EstimatorBenchParams
from plants.sensors import ImuParams
from rig import config, schema
from rig.commands.run import build_experiment
from rig.errors import ConfigError
from tests.conftest import HELICOPTER, ROOT, run_cli

RIGS = sorted((ROOT / "rigs").glob("*.toml"))
SPECIAL = [math.nan, math.inf, -math.inf, 0, 0.0, -1, -1.0, -1e308, 1e308, 5e-324, 2**63, -(2**63), 10**30]
#: keys whose field admits +inf (``"finite": False``): a joint without a stop
INFINITY_ALLOWED = {"plant.outer.limit_rad", "plant.inner.limit_rad", "plant.bar.limit_rad"}
TYPED_TABLES = {"imu": ImuParams, "estimators": EstimatorBenchParams}

Path_ = tuple[str | int, ...]


def numeric_leaves(node: Any, path: Path_ = ()) -> Iterator[Path_]:
    """Paths of every int/float (not bool) in a parsed TOML document, list items included."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from numeric_leaves(value, (*path, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from numeric_leaves(value, (*path, i))
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield path


def dotted(path: Path_) -> str:
    """The key as ``ConfigError`` spells it: ``plant.ranges[0].a1``."""
    out = ""
    for part in path:
        out = f"{out}[{part}]" if isinstance(part, int) else (f"{out}.{part}" if out else part)
    return out


def with_value(doc: dict[str, Any], path: Path_, value: Any) -> dict[str, Any]:
    doc = copy.deepcopy(doc)
    node: Any = doc
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    return doc


def load_everything(doc: dict[str, Any], source: str) -> None:
    """What ``rig run`` / ``rig estimators`` load from a rig document before anything runs."""
    cfg = config.from_document(doc, source)
    for name, table in cfg.experiment.items():
        if name == "sweep":
            build_experiment(name, cfg)
        elif name in TYPED_TABLES:
            schema.load(TYPED_TABLES[name], table, f"experiment.{name}", source)


def check(doc: dict[str, Any], path: Path_, value: Any, source: str) -> None:
    """A clean load or a one-line ConfigError; a non-finite value refused by its own key."""
    key = dotted(path)
    nonfinite = isinstance(value, float) and not math.isfinite(value)
    try:
        load_everything(with_value(doc, path, value), source)
    except ConfigError as exc:
        message = str(exc)
        assert "\n" not in message and exc.key, message
        if nonfinite:
            assert exc.key == key, message
        return
    assert not nonfinite or (value == math.inf and key in INFINITY_ALLOWED), f"{key}={value} loaded cleanly"


DOCS = {path.name: config.read_document(path) for path in RIGS}


def test_the_shipped_rigs_have_many_numeric_keys() -> None:
    counts = {name: len(list(numeric_leaves(doc))) for name, doc in DOCS.items()}
    assert len(counts) == len(RIGS) >= 6 and min(counts.values()) >= 10 and sum(counts.values()) > 150, counts


@pytest.mark.parametrize("rig", sorted(DOCS))
def test_every_numeric_key_with_every_special_value(rig: str) -> None:
    doc = DOCS[rig]
    load_everything(doc, rig)  # the shipped file itself loads
    for path in numeric_leaves(doc):
        for value in SPECIAL:
            check(doc, path, value, rig)


@pytest.mark.parametrize("rig", sorted(DOCS))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_random_values_at_random_numeric_keys(rig: str, data: st.DataObject) -> None:
    doc = DOCS[rig]
    path = data.draw(st.sampled_from(list(numeric_leaves(doc))), label="key")
    value = data.draw(st.one_of(st.floats(), st.integers(), st.sampled_from(SPECIAL)), label="value")
    check(doc, path, value, rig)


def test_nan_offset_no_longer_runs_a_whole_sweep_at_0_v(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--out", out, "--set", "experiment.offset=nan")
    assert code == 2 and err.strip() == f"rig run: error: {HELICOPTER}: experiment.sweep.offset: must be a finite number, got nan"
    assert not out.exists()


@pytest.mark.parametrize(
    ("assignment", "message"),
    [
        ("plant.delay_s=1e308", "plant.delay_s: must be <= 60.0, got 1e+308"),
        ("rate_hz=5e-324", "rate_hz: must be >= 0.001, got 5e-324"),
        ("experiment.settle_s=1e308", "experiment.sweep.settle_s: plans a run of inf s (must be finite and > 0)"),
        ("experiment.settle_s=1e6", "experiment.sweep.settle_s: plans 6.00039e+06 s, more than --max-duration 14400 s"),
        ("experiment.freq_hz=[1e308]", "experiment.sweep.freq_hz: must be <= 10000.0, got 1e+308"),
    ],
)
def test_huge_values_that_used_to_crash_the_run_are_refused_up_front(tmp_path: Path, capsys: pytest.CaptureFixture[str], assignment: str, message: str) -> None:
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--out", tmp_path / "x.mcap", "--set", assignment)
    assert code == 2 and err.strip().endswith(message) and len(err.strip().splitlines()) == 1


def test_a_field_may_admit_infinity_but_never_nan() -> None:
    @dataclasses.dataclass(frozen=True)
    class Stop:
        limit_rad: float = dataclasses.field(default=0.0, metadata={"min": 0.0, "finite": False})
        gains: list[float] = dataclasses.field(default_factory=list)

    assert schema.load(Stop, {"limit_rad": math.inf}).limit_rad == math.inf
    with pytest.raises(ConfigError, match=r"^limit_rad: must be a finite number, got nan$"):
        schema.load(Stop, {"limit_rad": math.nan})
    with pytest.raises(ConfigError, match=r"^limit_rad: must be >= 0.0, got -inf$"):
        schema.load(Stop, {"limit_rad": -math.inf})
    with pytest.raises(ConfigError, match=r"^gains\[1\]: must be a finite number, got inf$"):
        schema.load(Stop, {"gains": [1.0, math.inf]})
    with pytest.raises(ConfigError, match=r"^gains\[0\]: too large for a float"):
        schema.load(Stop, {"gains": [10**400]})


def test_a_gimbal_joint_without_a_stop_may_say_inf() -> None:
    import numpy as np

    from plants import registry

    gimbal = ROOT / "rigs" / "gimbal-quad.toml"
    plants = [registry.build(config.load(gimbal, [f"plant.inner.limit_rad={v}"])[0].plant) for v in ("inf", "0")]
    x, u = plants[0].operating_point()
    x = x + 0.5  # beyond the shipped 0.35-rad stop
    np.testing.assert_array_equal(plants[0].f(0.0, x, u, plants[0].params), plants[1].f(0.0, x, u, plants[1].params))
