"""`railsweep router` is the standalone router of services.bus.router behind the main command."""

import signal
import subprocess
import sys


def test_railsweep_router_announces_its_endpoint_and_stops_on_sigterm():
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "router", "--listen", "tcp/127.0.0.1:0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        assert "listening on tcp/127.0.0.1:" in line
        port = int(line.rsplit(":", 1)[1])
        assert port > 0
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
