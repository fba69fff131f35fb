"""A helper process: a fresh interpreter that runs one module's loop, and this process's end of
the pipe to it.

Used by the MPC's second lane (`sar_viz.planner.mpc.pool`) and by the belief map's process
(`sar_viz.estimator.belief_process`). The helper is `python -P -m MODULE FD`, in its own session
(a terminal's Ctrl-C or a signal to this process's group does not reach it; its loop ignores
them and ends when the pipe closes, so it never outlives this process). Messages are pickled
`(kind, payload)` pairs; a helper that stops answering, or whose pipe closes, is stopped and
marked not `alive` (its user then does the work itself).
"""

from __future__ import annotations

import logging
import multiprocessing.connection
import os
import resource
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any


def ignore_the_parents_signals() -> None:
    """In the helper: Ctrl-C, and a SIGTERM or SIGHUP sent to the whole process group, are the
    parent's to handle (it finishes the step it is in, then closes the pipe)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)


def own_peak_rss_mb() -> float:
    """This process's own peak resident memory [MB]: VmHWM, which an exec resets (a helper's
    `ru_maxrss` starts from its parent's peak when it was forked, hundreds of MB that are not
    its own), else `ru_maxrss` (Linux reports it in KiB)."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def helper_connection() -> multiprocessing.connection.Connection:
    """In the helper (`python -m MODULE FD`): its end of the pipe."""
    return multiprocessing.connection.Connection(int(sys.argv[1]))


class HelperProcess:
    """One helper process and this process's end of its pipe."""

    def __init__(self, process: subprocess.Popen[bytes],
                 conn: multiprocessing.connection.Connection, label: str,
                 log: logging.Logger):
        self.process = process
        self.conn = conn
        self.label = label
        self._log = log
        self.alive = True

    @property
    def pid(self) -> int | None:
        return self.process.pid

    @classmethod
    def start(cls, module: str, first_message: Any, label: str,
              log: logging.Logger) -> HelperProcess | None:
        """Start `python -P -m module FD` and send it `first_message`; None (logged at INFO,
        as `label`) if it cannot be started."""
        # a fresh interpreter running the module, not multiprocessing's spawn or fork: spawn
        # re-imports the parent's main script (an unguarded user script would run again) and
        # fork would copy the threads of a running server mid-operation
        ours, theirs = socket.socketpair()
        # the helper imports this very sar_viz, however the parent found it (sys.path edits)
        package_root = str(Path(__file__).resolve().parents[1])
        python_path = os.pathsep.join(p for p in (package_root, os.environ.get("PYTHONPATH"))
                                      if p)
        env = {**os.environ, "PYTHONPATH": python_path,
               "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1")}
        try:
            process = subprocess.Popen(
                # -P: `-m` would put the working directory first on sys.path, and a folder
                # named sar_viz there (a checkout) would be the helper's sar_viz
                [sys.executable, "-P", "-m", module, str(theirs.fileno())],
                pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL, env=env, close_fds=True,
                # its own session: a terminal's Ctrl-C or a signal to the parent's process
                # group does not reach it, not even before its loop ignores them
                start_new_session=True,
            )
        except OSError as err:
            log.info("%s process not started (%s): working in one process", label, err)
            ours.close()
            theirs.close()
            return None
        theirs.close()
        conn = multiprocessing.connection.Connection(ours.detach())
        helper = cls(process, conn, label, log)
        if not helper.send(first_message):
            return None
        return helper

    def send(self, message: Any) -> bool:
        try:
            self.conn.send(message)
            return True
        except (OSError, ValueError):
            self._fail("its pipe closed")
            return False

    def ask(self, message: tuple[str, Any], answer: str, timeout_s: float) -> Any:
        """Send `message`, return the payload of the `answer` (None if the helper failed)."""
        return self.receive(answer, timeout_s) if self.send(message) else None

    def receive(self, expected: str, timeout_s: float) -> Any:
        """The payload of the answer to the oldest request not yet answered, of kind
        `expected` (None if the helper failed: it is stopped)."""
        try:
            if not self.conn.poll(timeout_s):
                self._fail(f"no answer in {timeout_s:g} s")
                return None
            kind, payload = self.conn.recv()
        except (EOFError, OSError, ValueError):
            self._fail("its pipe closed")
            return None
        if kind != expected:
            self._fail(f"unexpected answer {kind!r}")
            return None
        return payload

    def _fail(self, why: str) -> None:
        if self.alive:
            self._log.warning("%s process %s stopped being used: %s", self.label, self.pid, why)
        self.alive = False
        self.stop()

    def stop(self) -> None:
        self.alive = False
        try:
            self.conn.send(("stop", None))
        except (OSError, ValueError):
            pass
        try:
            self.process.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=2.0)
        self.conn.close()
