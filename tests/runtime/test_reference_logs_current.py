"""The reference logs in logs/ were written by today's rig files and experiments (`make logs` after a change).

`rig replay-ci` replays each log against the plant the log itself records, so it passes on a log written
with a rig file that has changed since: until 25 Dec 2026 `logs/helicopter-landing.mcap` kept the helicopter's
range models of 15 Dec (b = 0.3646 where the rig now has the seed's corrected 0.1853), and its landing ended
2.2 mrad off and 2.47 V peak where today's ends 1.0 mrad off and 1.61 V. This test catches that drift.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import pytest

from plants import registry as plant_registry
from rig import config
from rig.commands._common import split_overrides
from rig.commands.run import build_experiment
from rig.logread import read

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "logs"))
from regenerate import LOGS  # noqa: E402  (logs/ is data plus its one script, not a package)


def _plain(value: Any) -> Any:
    """``value`` as the log's metadata stores it (JSON: tuples become lists)."""
    return json.loads(json.dumps(value))


def _first_difference(logged: Any, today: Any, key: str = "") -> str | None:
    """The dotted key of the first place ``logged`` and ``today`` differ, with both values. Numbers agree within
    1e-9 relative: a design through LAPACK (the hold's mixer pseudo-inverse) differs in its last bits between CPU
    kinds (1.8692064155214005 N·m here against 1.8692064155214019 on the machine that wrote the logs before)."""
    if isinstance(logged, dict) and isinstance(today, dict):
        for name in sorted(set(logged) | set(today), key=str):
            found = _first_difference(logged.get(name), today.get(name), f"{key}.{name}" if key else name)
            if found is not None:
                return found
        return None
    if isinstance(logged, list) and isinstance(today, list) and len(logged) == len(today):
        for i, (a, b) in enumerate(zip(logged, today)):
            found = _first_difference(a, b, f"{key}[{i}]")
            if found is not None:
                return found
        return None
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (logged, today))
    if not (math.isclose(logged, today, rel_tol=1e-9, abs_tol=1e-12) if numbers else logged == today):
        return f"{key}: logged {str(logged)[:120]}, today {str(today)[:120]}"
    return None


@pytest.mark.parametrize("name", sorted(LOGS))
def test_a_reference_log_records_what_its_command_would_run_today(name):
    experiment_name, rig_path, assignments, _ = LOGS[name]
    cfg, document = config.load(ROOT / rig_path, split_overrides(assignments, experiment_name))  # as `rig run` does
    experiment = build_experiment(experiment_name, cfg, backend="lockstep")
    plant = plant_registry.build(cfg.plant)
    log = read(ROOT / "logs" / f"{name}.mcap")
    today = {
        "rig document": _plain(document),
        "experiment": _plain({"name": experiment.name, **experiment.describe()}),
        "plant": _plain({"delay_s": cfg.plant.delay_s, "noise_std": cfg.plant.noise_std, "seed": cfg.plant.seed,
                         **plant.describe()}),
    }
    logged = {
        "rig document": log.metadata["rig"]["document"],
        "experiment": {k: v for k, v in log.metadata["experiment"].items() if k != "checked_plan"},
        "plant": log.metadata["plant"],
    }
    for record in today:
        difference = _first_difference(logged[record], today[record])
        assert difference is None, (f"logs/{name}.mcap is stale: its {record} differs from what "
                                    f"logs/regenerate.py's command gives today at {difference}; run `make logs`")
