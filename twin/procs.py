"""Child processes of the benchmarks: ``python ...`` children on this checkout, their
output kept by threads (a full pipe would stall them), free loopback ports, and waiting
on a condition (the benchmarks' and the tests' one way to wait)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from twin.resources import import_root, source_root


class Child:
    """A ``python ARGS...`` child (``Child.twin`` for ``python -m twin.cli ...``);
    threads drain its stdout and stderr and keep the lines."""

    def __init__(self, name: str, python_args: list[str]):
        self.name = name
        env = {**os.environ, "PYTHONPATH": str(import_root()), "PYTHONUNBUFFERED": "1"}
        # in the checkout (an installed twin: the caller's folder, never site-packages)
        self.proc = subprocess.Popen([sys.executable, *map(str, python_args)],
                                     cwd=source_root(),
                                     env=env, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.out: list[str] = []
        self.err: list[str] = []
        self._readers = [threading.Thread(target=self._drain, args=(s, lines), daemon=True)
                         for s, lines in ((self.proc.stdout, self.out),
                                          (self.proc.stderr, self.err))]
        for t in self._readers:
            t.start()

    @classmethod
    def twin(cls, name: str, args: list[str]) -> Child:
        return cls(name, ["-m", "twin.cli", *args])

    @staticmethod
    def _drain(stream, lines: list[str]) -> None:
        for line in stream:
            lines.append(line.rstrip("\n"))

    def wait_line(self, word: str, timeout_s: float) -> str:
        """The first stderr line containing ``word``; fails if the child ends first."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.err):
                if word in line:
                    return line
            if self.proc.poll() is not None:
                raise RuntimeError(f"{self.name} ended (exit {self.proc.returncode}) before "
                                   f"{word!r}:\n{self.stderr_tail()}")
            time.sleep(0.05)
        raise RuntimeError(f"{self.name}: no {word!r} within {timeout_s} s:\n"
                           f"{self.stderr_tail()}")

    def stderr_tail(self, n: int = 20) -> str:
        return "\n".join(self.err[-n:])

    def cpu_s(self) -> float:
        """User + system CPU seconds so far (all threads), from /proc."""
        return process_cpu_s(self.proc.pid)

    def interrupt_and_wait(self, timeout_s: float = 60.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait(timeout=5)
        for t in self._readers:
            t.join(timeout=5)
        return code

    def wait(self, timeout_s: float) -> int:
        """The exit code, once the child has ended and its output is read."""
        code = self.proc.wait(timeout=timeout_s)
        for t in self._readers:
            t.join(timeout=5)
        return code

    @property
    def stdout(self) -> str:
        return "\n".join(self.out)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


def process_cpu_s(pid: int) -> float:
    """utime + stime of a process (Linux /proc), in seconds; NaN elsewhere."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def wait_for(cond, timeout_s: float, what: str, poll_s: float = 0.1):
    """``cond()``'s first truthy value within ``timeout_s``; a RuntimeError naming
    ``what`` and the last value otherwise."""
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = cond()
        if last:
            return last
        time.sleep(poll_s)
    raise RuntimeError(f"not within {timeout_s} s: {what} (last: {last!r:.200})")


_PORTS_GIVEN: set[int] = set()


def free_port() -> int:
    """A loopback TCP port free now, never one this process was given before: the
    kernel may hand a port just released to the next bind, so two calls in a row (an
    HTTP port, then a zenoh hub) could otherwise name the same one."""
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _PORTS_GIVEN:
            _PORTS_GIVEN.add(port)
            return port
