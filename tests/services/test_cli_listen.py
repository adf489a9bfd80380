"""`run`/`serve` refuse an embedded router on port 0 when local workers must reach it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from services.settings import EphemeralPortError, Settings

ROOT = Path(__file__).resolve().parents[2]


def railsweep(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """The `railsweep` entry point as a subprocess (bounded: a hang fails the test)."""
    return subprocess.run([sys.executable, "-m", "services.cli", *args], capture_output=True,
                          text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT), **env},
                          cwd=ROOT, check=False)


@pytest.mark.parametrize("command", ["run", "serve"])
def test_port_0_with_local_workers_exits_2(command: str, tmp_path: Path) -> None:
    extra = ([str(ROOT / "examples" / "small.json"), "--out", str(tmp_path / "out")]
             if command == "run" else ["--host", "127.0.0.1", "--port", "0"])
    proc = railsweep(command, *extra, "--workers", "1", "--listen", "tcp/127.0.0.1:0",
                     env={"RAILSWEEP_ARCHIVE": str(tmp_path / "archive")})
    assert proc.returncode == 2, proc.stderr
    assert "port 0" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


def test_worker_endpoints_refuse_port_0_but_not_a_connect_list() -> None:
    with pytest.raises(EphemeralPortError, match="port 0"):
        Settings(listen=["tcp/127.0.0.1:0"], connect=[]).worker_endpoints()
    assert Settings(listen=["tcp/127.0.0.1:0"], connect=["tcp/127.0.0.1:7500"]
                    ).worker_endpoints() == ["tcp/127.0.0.1:7500"]
    assert Settings(listen=["tcp/0.0.0.0:7447"], connect=[]
                    ).worker_endpoints() == ["tcp/127.0.0.1:7447"]
