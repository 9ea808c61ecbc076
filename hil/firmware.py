"""The firmware as a separate native process: start it, learn its port, kill it, restart it.

The harness must never hang on it: start-up waits for the "READY" line with a timeout, and a
process that exits on its own (a crash, a sanitizer abort) is detected and reported, not waited on.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import tempfile
import time
from pathlib import Path


class FirmwareError(RuntimeError):
    """The firmware did not start, or died when nobody killed it."""


class FirmwareProcess:
    """One firmware process; `restart()` starts a fresh one with the same arguments."""

    def __init__(self, exe: Path, args: list[str], start_timeout_s: float = 10.0) -> None:
        self.exe = Path(exe)
        self.args = list(args)
        self.start_timeout_s = start_timeout_s
        self.proc: subprocess.Popen[bytes] | None = None
        self.port: int | None = None
        self.starts = 0
        self.kills = 0
        self.crashes: list[int] = []  # exit statuses of processes that ended without being killed
        self._stderr = tempfile.TemporaryFile()

    def start(self) -> int | None:
        """Start and wait for "READY udp PORT" (or "READY socketcan CH"); returns the UDP port."""
        self.proc = subprocess.Popen(
            [str(self.exe), *self.args], stdout=subprocess.PIPE, stderr=self._stderr, stdin=subprocess.DEVNULL
        )
        self.starts += 1
        assert self.proc.stdout is not None
        deadline = time.monotonic() + self.start_timeout_s
        line = b""
        while not line.endswith(b"\n"):
            left = deadline - time.monotonic()
            if left <= 0 or self.proc.poll() is not None:
                self.stop()
                raise FirmwareError(f"firmware did not report READY: {line!r} {self.stderr_text()[-500:]}")
            r, _, _ = select.select([self.proc.stdout], [], [], left)
            if r:
                ch = os.read(self.proc.stdout.fileno(), 1)
                if not ch:
                    continue
                line += ch
        words = line.decode(errors="replace").split()
        self.port = int(words[2]) if len(words) >= 3 and words[1] == "udp" else None
        return self.port

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def check(self) -> None:
        """Record a process that ended without being killed (a crash)."""
        if self.proc is not None and self.proc.poll() is not None:
            self.crashes.append(self.proc.returncode)
            self.proc = None

    def kill(self) -> None:
        """SIGKILL: no chance to clean up, like pulling the power."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=5)
            self.kills += 1
        self.proc = None

    def restart(self) -> int | None:
        self.kill()
        return self.start()

    def stop(self) -> int | None:
        """SIGTERM, then SIGKILL after a grace period; returns the exit status."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=2)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        rc = self.proc.returncode
        if self.proc.stdout:
            self.proc.stdout.close()
        self.proc = None
        return rc

    def stderr_text(self) -> str:
        self._stderr.seek(0)
        return self._stderr.read().decode(errors="replace")

    def rss_kib(self) -> int | None:
        """Resident set size from /proc (soak runs check it stays flat)."""
        if not self.alive() or self.proc is None:
            return None
        try:
            for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
        except OSError:
            return None
        return None
