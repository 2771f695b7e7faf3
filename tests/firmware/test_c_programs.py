"""The firmware's host-built C tests, run under ASan + UBSan: unit tests of the core and a bounded fuzz run of the codec."""

from __future__ import annotations

import re
import subprocess

from tests.conftest import FIRMWARE, firmware_build

FUZZ_ITERATIONS = 200_000  # ~2 s here; `firmware/build/fuzz-codec 10000000 firmware/vectors SEED` for a long run


def run(*argv: str) -> str:
    result = subprocess.run([str(firmware_build() / argv[0]), *argv[1:]], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "runtime error" not in result.stderr and "AddressSanitizer" not in result.stderr, result.stderr
    return result.stdout


def test_c_unit_tests_of_watchdog_quadrature_dac_and_board_pass() -> None:
    out = run("test-units")
    match = re.search(r"test-units: (\d+) tests, (\d+) checks, 0 failures", out)
    assert match, out
    assert int(match[1]) >= 17 and int(match[2]) >= 200


def test_the_codec_survives_a_bounded_fuzz_run() -> None:
    out = run("fuzz-codec", str(FUZZ_ITERATIONS), str(FIRMWARE / "vectors"))
    match = re.search(r"fuzz-codec: (\d+) iterations \((\d+) random, (\d+) mutated from (\d+) vectors\)", out)
    assert match, out
    iterations, random_inputs, mutated, vectors = map(int, match.groups())
    assert iterations == random_inputs + mutated == FUZZ_ITERATIONS
    assert random_inputs > FUZZ_ITERATIONS // 5 and mutated > FUZZ_ITERATIONS // 2 and vectors > 250
    print(out.strip())  # the iteration count, in the test's captured output (pytest -s shows it)


def test_the_sanitizers_are_live_in_the_test_builds() -> None:
    """A sanitizer that is not linked in would let the fuzz run pass vacuously."""
    symbols = subprocess.run(["nm", str(firmware_build() / "fuzz-codec")], capture_output=True, text=True, check=True).stdout
    assert "__asan_init" in symbols and "__ubsan_handle" in symbols
