"""The README's two commands answer --help with their usage and exit 0 (no venv work)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("script", ["serve", "test"])
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help_prints_usage_and_exits_0(script: str, flag: str) -> None:
    done = subprocess.run(
        ["bash", str(ROOT / "scripts" / script), flag],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"usage: scripts/{script}")
    assert "Traceback" not in done.stderr and "pip" not in done.stderr
