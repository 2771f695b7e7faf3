"""Rerun in rig's own processes: its command-line tool, and its usage analytics kept off.

rerun-sdk sends anonymous usage data unless its analytics config says no
(``rerun analytics disable`` writes ``rerun/analytics.json`` in the config
folder). rig does not want its runs, tests or CI to phone home, nor to change
the user's own rerun settings, so the processes where rig uses rerun (the log
writer with ``--view``, ``rig view``, the tests' ``rerun`` calls) point
``XDG_CONFIG_HOME`` at a private folder (``CONFIG_DIR``) whose analytics
config is disabled.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

CONFIG_DIR = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rig" / "rerun-config"


def cli() -> Path | None:
    """The ``rerun`` executable next to this Python (installed by rerun-sdk), or None."""
    path = Path(sys.executable).with_name("rerun")
    return path if path.exists() else None


def quiet_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """``base`` (default: this process's environment) with rerun's config in ``CONFIG_DIR``, analytics disabled there."""
    env = dict(os.environ if base is None else base)
    env["XDG_CONFIG_HOME"] = str(CONFIG_DIR)
    if not (CONFIG_DIR / "rerun" / "analytics.json").exists():
        CONFIG_DIR.mkdir(parents=True, exist_ok=True)
        rerun = cli()
        if rerun is not None:
            subprocess.run([str(rerun), "analytics", "disable"], env=env, capture_output=True, timeout=60, check=False)
    return env


def quiet_here() -> None:
    """Keep rerun's analytics off in this process (call before the first ``rr.init``)."""
    os.environ.update(quiet_env())
