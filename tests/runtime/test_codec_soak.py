"""The codec fuzz tests, 50 times longer (``-m slow``): every protocol's decoder against random and cut bytes."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.conftest import ROOT

FUZZ_FILES = ["test_canbus.py", "test_canopen_encoder.py", "test_dronecan.py", "test_ioboard_codec.py", "test_maestro.py",
              "test_mavlink.py", "test_razor_codec.py"]


@pytest.mark.slow
def test_every_codec_fuzz_test_fifty_times_longer() -> None:
    paths = [str(ROOT / "tests" / "runtime" / name) for name in FUZZ_FILES]
    env = {**os.environ, "RIG_FUZZ_SCALE": "50"}
    result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k", "any or fuzz or random or chunk",
                             *paths], cwd=ROOT, env=env, capture_output=True, text=True, timeout=3600)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
