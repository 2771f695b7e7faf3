"""What a run imports before its first cycle: a gimbal run, host and emulator process, needs none of SciPy's
linear algebra, optimizers or signal processing (about 1 s of imports here, before every run), and a rig without a
CAN bus does not import python-can (0.1 s of the emulator process's start here).

A fresh interpreter does the work, then lists its modules (``sys.modules``): the figures are the README's
("Start-up"); these tests hold the imports that made them.
"""

from __future__ import annotations

from tests.conftest import fresh_interpreter

SCIPY_PARTS = {"scipy.linalg", "scipy.optimize", "scipy.signal", "scipy.integrate", "scipy.stats"}


def modules_after(code: str) -> set[str]:
    """The modules a fresh interpreter holds after running ``code``."""
    return fresh_interpreter(code)[1]


def test_a_lockstep_gimbal_hold_runs_without_scipy_s_heavy_parts_or_python_can(tmp_path) -> None:
    """The whole ``rig run hold`` (rig file, experiment, session, lockstep devices, log) on the gimbal: the hold's gain
    design (``controllers.attitude_design``) and the ZOH of LTI plants (``plants.discretize``) are imported only by
    what uses them."""
    out = tmp_path / "hold.mcap"
    modules = modules_after("import rig.cli\n"
                            f"assert rig.cli.main(['run', 'hold', '--rig', 'rigs/gimbal-quad.toml', '--out', {str(out)!r}, "
                            "'--set', 'experiment.hold.duration_s=0.2']) == 0")
    assert {"experiments.hold", "controllers.attitude_hold", "plants.simulate"} <= modules
    assert not (SCIPY_PARTS | {"controllers.attitude_design", "controllers.sigma_stability", "can"}) & modules
    assert out.exists()


def test_the_emulator_process_starts_without_scipy_s_heavy_parts_or_python_can() -> None:
    """Its imports are on every emulated run's path to the first cycle (the host waits for its ports)."""
    modules = modules_after("import drivers.emulator_process")
    assert "drivers.sim_world" in modules and not (SCIPY_PARTS | {"can"}) & modules


def test_the_zoh_imports_its_expm_when_it_is_first_used() -> None:
    """``plants.discretize.zoh`` alone, in a fresh interpreter: it imports SciPy's ``expm`` itself and gives the exact
    ZOH of ``x' = −a x + b u``: ``Ad = e^{−a dt}``, ``Bd = b (1 − e^{−a dt}) / a``."""
    modules = modules_after("import numpy as np\nfrom plants.base import StateSpace\nfrom plants.discretize import zoh\n"
                            "import sys\nassert 'scipy.linalg' not in sys.modules\n"
                            "a, b, dt = 2.0, 3.0, 0.1\n"
                            "ad, bd = zoh(StateSpace(np.array([[-a]]), np.array([[b]]), np.eye(1), np.zeros((1, 1))), dt)\n"
                            "assert abs(ad[0, 0] - np.exp(-a * dt)) < 1e-15 and abs(bd[0, 0] - b * (1 - np.exp(-a * dt)) / a) < 1e-15")
    assert "scipy.linalg" in modules
