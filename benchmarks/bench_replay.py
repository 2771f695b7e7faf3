"""Replay speed (× real time) of each reference log in logs/, per mode its expectations file asks for.

    .venv/bin/python -m benchmarks.bench_replay
"""

from __future__ import annotations

from pathlib import Path

from rig import replayci

LOGS = Path(__file__).resolve().parents[1] / "logs"


def main() -> None:
    """Print one line per replay: log, mode, plant, simulated seconds per wall second."""
    print(f"{'log':32s} {'mode':12s} {'plant':26s} {'× real time':>12s}")
    for result in replayci.run(LOGS):
        print(f"{Path(result.log).name:32s} {result.mode:12s} {result.plant:26s} {result.speed_x:12.1f}")


if __name__ == "__main__":
    main()
