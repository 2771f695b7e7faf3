"""``rig run NAME --help`` lists the experiment's parameters (``rig.schemadoc``) as ``schema.load`` accepts them."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import pytest

from experiments.base import EXPERIMENTS, experiment_class
from experiments.sweep import SweepParams
from rig import config, schema, schemadoc
from rig.cli import build_parser
from rig.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]


def _help(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    with pytest.raises(SystemExit) as stop:
        build_parser("run").parse_args(["run", *argv])
    out, err = capsys.readouterr()
    assert stop.value.code == 0 and err == "", err
    return out


RIG_OF = {"delay": "helicopter", "disturbance": "gimbal-quad", "hold": "gimbal-quad", "landing": "helicopter",
          "staircase": "birotor-sim", "sweep": "helicopter"}  # a shipped rig whose [experiment.NAME] loads


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_every_parameter_is_listed_and_each_listed_key_is_one_the_loader_takes(name: str, capsys) -> None:
    out = _help(capsys, name, "--help")
    listed = [line.strip() for line in out.splitlines() if line.startswith(f"  experiment.{name}.")]
    cls = experiment_class(name).params_class
    top = {f.name for f in dataclasses.fields(cls) if f.init}
    assert {key.split(".")[2] for key in listed} == top  # no field left out, none invented at the top
    cfg, _ = config.load(ROOT / "rigs" / f"{RIG_OF[name]}.toml")
    complete = schema.dump(schema.load(cls, cfg.experiment.get(name, {}), f"experiment.{name}"))  # every key, valid
    checked = 0
    for doc in schemadoc.keys(cls):  # each listed key is one the loader reads: a bad value there is refused by that key
        *tables, leaf = doc.key.split(".")
        data = copy.deepcopy(complete)
        node = data
        for table in tables:
            node = node.get(table) if isinstance(node, dict) else None
        if not isinstance(node, dict) or "[]" in doc.key:
            continue  # inside a table this rig leaves unset
        node[leaf] = {"not": "a value of this key"} if not doc.kind.startswith("table") else 42
        with pytest.raises(ConfigError) as refused:
            schema.load(cls, data, f"experiment.{name}")
        assert refused.value.key == f"experiment.{name}.{doc.key}" and "unknown key" not in refused.value.message
        checked += 1
    assert checked >= len(top)


def test_the_sweep_listing_states_the_types_bounds_defaults_and_units(capsys) -> None:
    out = _help(capsys, "sweep", "--help")
    text = " ".join(out.split())
    assert "experiment.sweep.amplitude number > 0; required — sine amplitude, chirp magnitude or multisine peak [injection unit]" in text
    assert "experiment.sweep.freq_hz list of numbers, each > 0 and <= 10000; default [] — stepped: frequencies [Hz]" in text
    assert 'experiment.sweep.excitation "stepped" | "chirp" | "multisine"; default "stepped"' in text
    assert "experiment.sweep.settle_s number >= 0, or none; default: unset — settling [s]" in text
    assert "experiment.sweep.input string, a command channel of the rig; default \"motor\"" in text
    assert "experiment.sweep.chirp table, or none; default: unset experiment.sweep.chirp.f_start_hz number > 0; required" in text
    # and the loader holds the listed bounds: amplitude 0 and a negative settling are refused, by key
    for key, value in (("amplitude", 0.0), ("settle_s", -1.0)):
        with pytest.raises(ConfigError, match=f"experiment.sweep.{key}"):
            schema.load(SweepParams, {"amplitude": 1.0, key: value}, "experiment.sweep")


def test_after_rig_and_set_the_listing_says_what_this_rig_sets(capsys) -> None:
    rig = str(ROOT / "rigs" / "gimbal-quad.toml")
    out = _help(capsys, "hold", "--rig", rig, "--set", "experiment.hold.kd=[0.5, 0.15, 1.25]", "--help")
    text = " ".join(out.split())
    assert f"what {rig} sets" in text
    assert "experiment.hold.kd [number, number, number], each >= 0; required; this rig: [0.5, 0.15, 1.25]" in text
    assert "experiment.hold.dcm.kp number > 0; default 1 — proportional gain [1/s]" in text  # not in the rig file: no value


def test_an_unreadable_rig_is_said_and_the_listing_still_comes(capsys, tmp_path) -> None:
    out = _help(capsys, "landing", "--rig", str(tmp_path / "missing.toml"), "--help")
    assert "missing.toml not read:" in out and "no such rig file" in out and "  experiment.landing.target_rad" in out


def test_help_before_the_experiment_points_to_the_listing(capsys) -> None:
    out = _help(capsys, "--help")
    assert out.rstrip().endswith("`rig run EXPERIMENT --help` lists the experiment's parameters.")
    assert "experiment.sweep." not in out


def test_a_nested_table_s_increasing_bounded_pair_is_stated_as_the_loader_checks_it() -> None:
    """``schemadoc.keys`` on a description type: a ``[start, stop]`` band with ``each``, ``gt`` and ``increasing``."""
    from experiments.excitation import ChirpDescription

    band = next(doc for doc in schemadoc.keys(ChirpDescription) if doc.key == "band_hz")
    assert (band.kind, band.default) == ("[number, number], each > 0, each item above the one before", "required")
    with pytest.raises(ConfigError, match="band_hz"):
        schema.check({"each": True, "gt": 0.0, "increasing": True}, (2.0, 1.0), "band_hz")
