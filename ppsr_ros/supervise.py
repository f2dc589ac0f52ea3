"""One process supervisor: start processes, watch them, stop every one with deadlines (no rclpy).

Used by ``ppsr record``, the demo and the topic-level tests. Stopping a process sends ``SIGINT`` (a
node closes cleanly: the recorder writes its summary), then ``SIGTERM``, then ``SIGKILL`` to its
process group, each after a deadline; :meth:`Supervisor.stop_all` stops them in the reverse order of
their start, so a recorder started after a simulator is stopped first.
"""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path
from typing import IO

__all__ = ['Supervisor']


class Supervisor:
    """The processes of one job; a context manager that stops them all on exit, whatever happened.

    Args:
        log_dir: each process's stderr (and stdout unless piped) goes to ``<log_dir>/<name>.log``.
        new_session: start each process in a session of its own (a terminal's Ctrl-C then reaches only
            the supervising process, which stops the others in order; the whole group can be killed).
    """

    def __init__(self, log_dir: Path, *, new_session: bool = True) -> None:
        self.log_dir = Path(log_dir)
        self.new_session = new_session
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: dict[str, tuple[Path, IO[bytes]]] = {}

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()

    def start(self, name: str, cmd: list[str], *, env: dict[str, str] | None = None,
              pipe_stdout: bool = False) -> subprocess.Popen[bytes]:
        """Start ``cmd`` as ``name`` (unique within the job); ``pipe_stdout``: its stdout is readable."""
        if name in self.procs:
            raise ValueError(f'a process named {name!r} was already started')
        self.log_dir.mkdir(parents=True, exist_ok=True)
        path = self.log_dir / f'{name}.log'
        log = open(path, 'wb')  # noqa: SIM115 (closed by stop_all)
        self._logs[name] = (path, log)
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE if pipe_stdout else log, stderr=log,
                                env=dict(os.environ, PYTHONUNBUFFERED='1', **(env or {})),
                                start_new_session=self.new_session)
        self.procs[name] = proc
        return proc

    def log_path(self, name: str) -> Path:
        return self._logs[name][0]

    def log(self, name: str) -> str:
        """What the process has written to its log so far."""
        self._logs[name][1].flush()
        return self.log_path(name).read_text(errors='replace')

    def append_log(self, name: str, data: bytes) -> None:
        """Add to a process's log (e.g. the lines of a piped stdout that are not progress)."""
        self._logs[name][1].write(data)

    def exited(self) -> dict[str, int]:
        """The processes that have ended, with their exit codes."""
        return {name: p.returncode for name, p in self.procs.items() if p.poll() is not None}

    @staticmethod
    def stop(proc: subprocess.Popen[bytes], sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Stop one process: ``sig``, then SIGTERM, then SIGKILL of its group, each with a deadline."""
        if proc.poll() is not None:
            return int(proc.returncode)
        for s, t in ((sig, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            try:
                if s == signal.SIGKILL:
                    try:
                        os.killpg(proc.pid, s)  # the process and what it started in its session
                    except (ProcessLookupError, PermissionError):
                        proc.kill()  # not a group leader (started without a session of its own)
                else:
                    proc.send_signal(s)
            except ProcessLookupError:
                pass
            try:
                return int(proc.wait(timeout=t))
            except subprocess.TimeoutExpired:
                continue
        return int(proc.wait(timeout=1.0))

    def stop_all(self, timeout: float = 10.0) -> dict[str, int]:
        """Stop every process, the last started first; close the logs; the exit codes by name."""
        codes = {}
        for name, proc in reversed(list(self.procs.items())):
            codes[name] = self.stop(proc, timeout=timeout)
            if self.new_session:
                try:  # whatever the process started in its session
                    os.killpg(proc.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
        for _, log in self._logs.values():
            log.close()
        return codes
