"""The core package works without rerun; ``--viewer`` then says how to install it (issue 6, item 3).

Runs in subprocesses with ``sys.modules['rerun'] = None`` so ``import rerun``
fails exactly as it does without the extra, whether or not it is installed here.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

_BLOCK = "import sys; sys.modules['rerun'] = None; sys.modules['rerun_cli'] = None; "


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", _BLOCK + code], capture_output=True, text=True, timeout=120)


def test_core_never_imports_rerun() -> None:
    """Importing every module of the package (the viewer's too) and building the CLI loads no rerun."""
    code = ("import importlib, pkgutil, sys, circumsense\n"
            "for m in pkgutil.walk_packages(circumsense.__path__, 'circumsense.'):\n"
            "    m.name.endswith('__main__') or importlib.import_module(m.name)\n"
            "from circumsense.cli import build_parser; build_parser()\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rerun', 'rerun_cli', 'pyarrow')))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


@pytest.mark.parametrize("argv", [
    ["demo", "--viewer", "--seconds", "1"],
    ["demo", "--save-rrd", "x.rrd", "--seconds", "1"],
    ["run", "--port", "sim://?seed=1", "--viewer", "web", "--seconds", "1"],
    ["replay", "missing.mcap", "--viewer"],
])
def test_viewer_without_extra_exits_2_with_install_hint(argv: list[str]) -> None:
    proc = _run(f"from circumsense.cli import main; sys.exit(main({argv!r}))")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert 'pip install "circumsense[viewer]"' in lines[0]
    assert proc.stdout == ""


def test_api_without_extra_raises_viewer_error() -> None:
    proc = _run("from circumsense.config import load_config\n"
                "from circumsense.errors import ViewerError\n"
                "from circumsense.viz.rerun_viewer import RerunSink\n"
                "try:\n    RerunSink(load_config())\nexcept ViewerError as e:\n    print(e)\n")
    assert proc.returncode == 0, proc.stderr
    assert 'pip install "circumsense[viewer]"' in proc.stdout
