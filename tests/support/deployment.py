"""Helpers of the deployment tests (no tests here): railsweep processes started as real programs.

`Processes` starts commands with piped output read by threads (so they never block on a full
pipe), waits for the lines they announce themselves with, and stops every process it started:
SIGTERM first, SIGKILL after a bounded wait.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
STOP_TIMEOUT_S = 15.0
LOG_TAIL = 40  # lines of each stream shown when a wait fails


@dataclass
class _Stream:
    lines: list[str] = field(default_factory=list)
    changed: threading.Condition = field(default_factory=threading.Condition)
    closed: bool = False


class Proc:
    """One started process with its stdout and stderr lines collected as they arrive."""

    def __init__(self, name: str, args: list[str], env: dict[str, str]) -> None:
        self.name = name
        self.args = args
        self.popen = subprocess.Popen(args, cwd=REPO, env=env, stdin=subprocess.DEVNULL,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, bufsize=1)
        self.streams = {"stdout": _Stream(), "stderr": _Stream()}
        self._readers = [threading.Thread(target=self._read, args=(pipe, self.streams[key]),
                                          name=f"{name}-{key}", daemon=True)
                         for key, pipe in (("stdout", self.popen.stdout),
                                           ("stderr", self.popen.stderr))]
        for reader in self._readers:
            reader.start()

    @property
    def pid(self) -> int:
        return self.popen.pid

    @staticmethod
    def _read(pipe: object, stream: _Stream) -> None:
        for line in pipe:  # type: ignore[attr-defined]
            with stream.changed:
                stream.lines.append(line.rstrip("\n"))
                stream.changed.notify_all()
        with stream.changed:
            stream.closed = True
            stream.changed.notify_all()

    def wait_for(self, pattern: str, stream: str = "stdout",
                 timeout: float = 30.0) -> re.Match[str]:
        """The first line of `stream` matching `pattern`; waits for it (bounded) as it arrives."""
        regex = re.compile(pattern)
        s = self.streams[stream]
        seen = 0
        deadline = time.monotonic() + timeout
        with s.changed:
            while True:
                for line in s.lines[seen:]:
                    match = regex.search(line)
                    if match:
                        return match
                seen = len(s.lines)
                remaining = deadline - time.monotonic()
                if s.closed or remaining <= 0:
                    break
                s.changed.wait(remaining)
        raise AssertionError(f"{self.name}: no line matching {pattern!r} on {stream} within "
                             f"{timeout} s (exit code {self.popen.poll()})\n{self.tail()}")

    def tail(self, n: int = LOG_TAIL) -> str:
        """The last lines of both streams, for failure messages."""
        out = []
        for key, s in self.streams.items():
            with s.changed:
                lines = s.lines[-n:]
            out.append(f"--- {self.name} {key} (last {len(lines)} lines)\n" + "\n".join(lines))
        return "\n".join(out)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = STOP_TIMEOUT_S) -> int | None:
        """Send `sig`, wait up to `timeout` s, SIGKILL if still running; the exit code.

        None means the process had to be killed.
        """
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(5.0)
                self._join()
                return None
        self._join()
        return self.popen.returncode

    def _join(self) -> None:
        for reader in self._readers:
            reader.join(timeout=5.0)
        for pipe in (self.popen.stdout, self.popen.stderr):
            if pipe is not None:
                pipe.close()


class Processes:
    """Starts railsweep processes; `stop_all()` stops every one still running (newest first)."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        base = {k: v for k, v in os.environ.items() if not k.startswith("RAILSWEEP_")}
        base.update({"PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg"})
        base.update(env or {})
        self.env = base
        self.started: list[Proc] = []

    def python(self, name: str, module: str, *args: str,
               env: dict[str, str] | None = None) -> Proc:
        """`python -m module args...` with this interpreter, in the repository."""
        proc = Proc(name, [sys.executable, "-m", module, *args], {**self.env, **(env or {})})
        self.started.append(proc)
        return proc

    def router(self, listen: str = "tcp/127.0.0.1:0") -> tuple[Proc, str]:
        """A standalone router (`python -m services.bus.router`) and the endpoint it listens on."""
        proc = self.python("router", "services.bus.router", "--listen", listen)
        match = proc.wait_for(r"listening on (tcp/127\.0\.0\.1:\d+)")
        return proc, match.group(1)

    def stop_all(self) -> dict[str, int | None]:
        """Stop every started process (SIGTERM, then SIGKILL); exit codes by name."""
        codes: dict[str, int | None] = {}
        for proc in reversed(self.started):
            codes[proc.name] = proc.stop()
        self.started.clear()
        return codes
