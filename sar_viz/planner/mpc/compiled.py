"""Compiled block solvers: the same solver with its NLP functions compiled to machine code, kept
in a per-machine cache.

CasADi evaluates a block's objective, constraints and their derivatives in its virtual machine
by default; with `jit` it generates C for them and compiles it (gcc), which makes a FATROP solve
of a pair block 3-5x faster (measured: 13-18 ms -> 3.6-4.0 ms, the same iterate to the bit, the
same iterations). Compiling costs 2 s (a quadrotor block) to 94 s (ten bipeds, IPOPT's) of gcc per
block shape, so it is done once per machine and kept: a compiled solver is serialized with
`jit_serialize = "link"` (the blob names the shared library it loads) under `cache_dir()`,
keyed by a hash of the NLP, the solver and its options, and CasADi's version. A solver built
later loads it (~0.2 s, as long as building one anew takes) and starts with a fresh state, as a
new solver does (FATROP keeps state from one solve to the next: `sar_viz.planner.mpc.pool`).

Compiling runs in a child process (`python -m sar_viz.planner.mpc.compiled`), at low priority,
in a private temporary folder: CasADi writes its C source into the working directory, which is
never the user's. Until a shape's solver is compiled, blocks of that shape solve in the virtual
machine; a mission takes compiled solvers when it is built or reset, never mid-mission, and
either kind gives the same records.

`SAR_VIZ_MPC_COMPILE` says what happens on a cache miss: `background` (the default: compile in
a child while the mission goes on), `wait` (compile now and use it: how the figures in
docs/speed.md were taken), `off` (neither load nor compile: the tests, or a machine without a C
compiler). A failed compile is recorded in the cache (`failed.txt`) and not retried.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import casadi as ca

__all__ = ["CompiledSolvers", "cache_dir", "policy"]

_log = logging.getLogger(__name__)

POLICIES = ("background", "wait", "off")
COMPILE_FLAGS = ("-O1",)
"""gcc flags (measured on a pair block: -O1 compiles in ~25 s; the solve is 3-5x faster)."""
MAX_COMPILED_BIPEDS = 10
"""Blocks of more bipeds solve in the virtual machine: their C grows with the pairs (measured:
6 bipeds, 15 pairs, ~80 s of gcc and 1 GB of compiler memory; 10 bipeds, 45 pairs, 196 s and
2.5 GB for FATROP, 94 s and 1.9 GB for IPOPT, which solves such blocks; the loader's 24 would be
276 pairs), and such blocks are the transient start of a large team, when its bipeds stand
together in the start corner."""
LOCK_STALE_S = 1800.0
"""A compile lock older than this is taken to be left by a process that died."""
COMPILE_TIMEOUT_S = 3600.0
"""A compile that takes longer is given up (and recorded as failed)."""
BLOB = "solver.casadi"
FAILED = "failed.txt"
LOCK = ".lock"


def policy() -> str:
    """`SAR_VIZ_MPC_COMPILE` (module docstring); an unknown value counts as `off`."""
    value = os.environ.get("SAR_VIZ_MPC_COMPILE", "background").strip().lower()
    return value if value in POLICIES else "off"


def cache_dir() -> Path:
    """`SAR_VIZ_CACHE_DIR`, else `$XDG_CACHE_HOME/sar_viz`, else `~/.cache/sar_viz`; solvers
    live in its `mpc/` folder."""
    root = os.environ.get("SAR_VIZ_CACHE_DIR")
    if not root:
        xdg = os.environ.get("XDG_CACHE_HOME")
        root = os.path.join(xdg, "sar_viz") if xdg else os.path.join(Path.home(), ".cache",
                                                                      "sar_viz")
    return Path(root) / "mpc"


def solver_key(nlp_text: str, plugin: str, options: Mapping[str, Any]) -> str:
    """What a compiled solver depends on: the NLP (its serialized graph), the solver plugin
    and options, the compile flags and CasADi's version."""
    return _key(nlp_text, plugin, json.dumps(options, sort_keys=True, default=str))


@functools.lru_cache(maxsize=64)
def _key(nlp_text: str, plugin: str, options_json: str) -> str:
    # cached: every reset builds each shape's solver again, and a 6-biped NLP is 2.8 MB of
    # text to hash (its layout hands over the same str object, whose hash Python keeps)
    h = hashlib.sha256()
    for part in (nlp_text, plugin, options_json, " ".join(COMPILE_FLAGS),
                 str(getattr(ca, "__version__", "?"))):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


class CompiledSolvers:
    """This process's view of the cache: load a compiled solver, or have one compiled."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._queue: list[tuple[Path, str, str, dict[str, Any]]] = []
        self._worker: threading.Thread | None = None
        self._said: set[str] = set()

    def solver(self, plugin: str, nlp_text: str,
               options: Mapping[str, Any]) -> ca.Function | None:
        """The compiled solver of this NLP and options, new (a fresh state), or None: not
        compiled yet (compiling is then started, or done now, as `policy()` says) or off."""
        mode = policy()
        if mode == "off":
            return None
        key = solver_key(nlp_text, plugin, options)
        folder = cache_dir() / key
        loaded = self._load(key, folder)
        if loaded is not None or (folder / FAILED).exists():
            return loaded
        job = (folder, plugin, nlp_text, dict(options))
        if mode == "wait":
            _compile_in_child(*job)
            return self._load(key, folder)
        with self._lock:
            if all(j[0] != folder for j in self._queue):
                self._queue.append(job)
            if self._worker is None or not self._worker.is_alive():
                self._worker = threading.Thread(target=self._drain, name="mpc-compile",
                                                daemon=True)
                self._worker.start()
        return None

    def cached(self, plugin: str, nlp_text: str, options: Mapping[str, Any]) -> bool:
        """The compiled solver of this NLP and options is in the cache (nothing is loaded)."""
        return (cache_dir() / solver_key(nlp_text, plugin, options) / BLOB).is_file()

    def _load(self, key: str, folder: Path) -> ca.Function | None:
        # read again each time (the page cache keeps it): a blob is 1-60 MB of text
        try:
            blob = (folder / BLOB).read_text()
        except OSError:
            return None
        try:
            fn = ca.Function.deserialize(blob)
        except Exception as exc:  # a cache from another build, a library removed since
            if key not in self._said:
                _log.warning("compiled MPC solver %s could not be loaded (%s); solving in "
                             "CasADi's virtual machine", folder, exc)
                self._said.add(key)
            return None
        return fn

    def _drain(self) -> None:
        while True:
            with self._lock:
                if not self._queue:
                    self._worker = None
                    return
                job = self._queue.pop(0)
            _compile_in_child(*job)


COMPILED = CompiledSolvers()
"""The process's compiled solvers (`BlockNLP` asks it for each solver it builds)."""


def _compile_in_child(folder: Path, plugin: str, nlp_text: str,
                      options: Mapping[str, Any]) -> None:
    """Compile one solver into `folder` in a child process, unless another process holds
    its lock; a failure is written to `folder/failed.txt`. Never raises: a cache that cannot
    be written (a full disk, no permission) leaves the virtual machine solving."""
    try:
        _compile_or_record(folder, plugin, nlp_text, options)
    except OSError as exc:
        _log.warning("compiling an MPC solver into %s failed (%s); its blocks solve in "
                     "CasADi's virtual machine", folder, exc)


def _compile_or_record(folder: Path, plugin: str, nlp_text: str,
                       options: Mapping[str, Any]) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _log.warning("cannot create the MPC solver cache %s (%s)", folder, exc)
        return
    if not _take_lock(folder / LOCK):
        return
    work = Path(tempfile.mkdtemp(prefix="sar_viz_mpc_"))
    started = False
    try:
        job = work / "job.json"
        job.write_text(json.dumps({"folder": str(folder), "plugin": plugin, "nlp": nlp_text,
                                   "options": options}, default=str))
        cmd = [sys.executable, "-m", "sar_viz.planner.mpc.compiled", str(job)]
        try:
            started = True  # from here the child removes the lock and `work`
            done = subprocess.run(cmd, cwd=work, capture_output=True, text=True,
                                  timeout=COMPILE_TIMEOUT_S)
            error = None if done.returncode == 0 else (done.stderr or done.stdout)[-2000:]
        except (OSError, subprocess.SubprocessError) as exc:
            error = f"{type(exc).__name__}: {exc}"
        if error is not None and not (folder / BLOB).exists():
            (folder / FAILED).write_text(error)
            _log.warning("compiling an MPC solver failed (see %s); its blocks solve in "
                         "CasADi's virtual machine", folder / FAILED)
    finally:
        shutil.rmtree(work, ignore_errors=True)
        if not started:
            with contextlib.suppress(OSError):
                (folder / LOCK).unlink()


def _take_lock(path: Path) -> bool:
    """Create `path` exclusively (a stale one is replaced); False if another holds it."""
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                if time.time() - path.stat().st_mtime < LOCK_STALE_S:
                    return False
                path.unlink()
            except OSError:
                return False
            continue
        except OSError:
            return False
        with os.fdopen(fd, "w") as f:
            f.write(str(os.getpid()))
        return True
    return False


def _child(job_path: str) -> int:
    """The child: build the solver with `jit` in this (private, temporary) working directory,
    the library in the cache folder, and write its serialized form there atomically. It
    cleans up after itself (its working directory, the lock): a parent that exits meanwhile
    leaves it to finish the compile for the next process."""
    with contextlib.suppress(OSError):  # gcc inherits it; the tick keeps the cores it needs
        os.nice(10)
    job = json.loads(Path(job_path).read_text())
    folder = Path(job["folder"])
    try:
        return _build(job, folder)
    finally:
        shutil.rmtree(Path(job_path).parent, ignore_errors=True)
        with contextlib.suppress(OSError):
            (folder / LOCK).unlink()


def _build(job: dict[str, Any], folder: Path) -> int:
    nlp = ca.Function.deserialize(job["nlp"])
    options = dict(job["options"])
    options.update(jit=True, compiler="shell", jit_serialize="link", jit_cleanup=True,
                   jit_options={"compiler": "gcc", "flags": list(COMPILE_FLAGS),
                                "directory": str(folder) + os.sep, "cleanup": False,
                                "verbose": False})
    solver = ca.nlpsol("block_mpc", job["plugin"], nlp, options)
    blob = solver.serialize()
    tmp = folder / (BLOB + f".{os.getpid()}.tmp")
    tmp.write_text(blob)
    os.replace(tmp, folder / BLOB)
    for pattern in ("*.o", "*.c"):  # the library is what the blob loads
        for leftover in folder.glob(pattern):
            with contextlib.suppress(OSError):
                leftover.unlink()
    return 0


if __name__ == "__main__":
    raise SystemExit(_child(sys.argv[1]))
