"""Shared test set-up: a deterministic Hypothesis profile (STYLE.md)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from hypothesis import HealthCheck, settings

settings.register_profile(
    "deterministic",
    derandomize=True,
    database=None,  # CI and developers see the same examples; failures are pinned with @example
    deadline=None,
    max_examples=200,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, max_examples=50)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))

# The compiled zone rule and health checks (numba, in the test extra) are tested against their numpy code
# stage by stage (tests/mapping/test_zone_kernel.py, tests/health/test_health_kernel.py) and end to end
# (tests/pipeline/test_differential.py); elsewhere the numpy code runs, so that no test process (the
# CLI's among them) pays numba's start-up (~1 s). CIRCUMSENSE_NO_COMPILE=0 runs every test compiled.
os.environ.setdefault("CIRCUMSENSE_NO_COMPILE", "1")

# tests/support holds helpers shared across test folders: importable as ``support.<module>``.
sys.path.insert(0, str(Path(__file__).resolve().parent))


_HOSTILE_IDS: set[str] = set()


def pytest_collection_modifyitems(config, items) -> None:  # type: ignore[no-untyped-def]
    """Note the hostile-input cases (marker ``hostile``), to count them at the end."""
    _HOSTILE_IDS.update(item.nodeid for item in items if item.get_closest_marker("hostile") is not None)


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:  # type: ignore[no-untyped-def]
    """Print how many hostile-input cases ran (tests/cli/test_hostile_inputs.py), whatever -s or -q say."""
    stats = terminalreporter.stats
    ran = [r for key in ("passed", "failed", "error", "skipped", "xfailed", "xpassed") for r in stats.get(key, [])
           if getattr(r, "nodeid", None) in _HOSTILE_IDS and (r.when == "call" or r.outcome != "passed")]
    if ran:
        failed = sum(1 for r in ran if r.outcome == "failed")
        terminalreporter.write_line(f"hostile-input cases: {len(ran)} run, {failed} failed")
