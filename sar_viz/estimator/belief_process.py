"""The belief map in a helper process, so the two maps learn a step's data at the same time.

The maps stage is a large map's largest (docs/speed.md): the terrain map's and the belief map's
updates, one after the other, each many small NumPy operations that hold the GIL (two threads
took turns and ran x 1.06 slower than one). With `Mission(belief_process=True)` the belief map
lives in a helper process (`BeliefProcess`, a fresh interpreter running
`sar_viz.estimator.belief_helper`: `sar_viz.helper_process`)
and this process holds a `RemoteBeliefMap` in its place: `add_no_subject` is sent without
waiting for it, so the helper learns the step's "no subject" data while this process learns
the terrain's; what reads the belief (the auction's `ucb`, the metrics' `average_mean`, the
display's `grid()`) waits for the answer. The helper runs the same `BeliefMap` code on the
same inputs in the same order, so every result is the same to the bit
(tests/test_belief_process.py checks whole missions). Only large maps use it: a map small enough
for the exact GP stays in this process (`maps.uses_local_gp`).

The helper is sent the map's training set, drawn here from the mission's generator, so the
generator's sequence is the mission's either way. If the helper fails (killed, no answer in
`HELPER_TIMEOUT_S`), the map goes on in this process: it is rebuilt from the training set and
every "no subject" batch it was sent (kept here for that, ~16 bytes a point), so its data are
the same; its tracked variances then start afresh, and the mission's records may differ from
an uninterrupted run's in round-off (logged once).
"""

from __future__ import annotations

import logging
import multiprocessing.connection
import threading
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sar_viz.config import BeliefConfig, BeliefPointConfig, MapConfig
from sar_viz.estimator.gp import as_points
from sar_viz.estimator.localgp import TileGrid, TileId
from sar_viz.estimator.maps import DEFAULT_BACKEND, BeliefGrid, BeliefMap, uses_local_gp
from sar_viz.helper_process import HelperProcess, ignore_the_parents_signals, own_peak_rss_mb

_log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

HELPER_TIMEOUT_S = 120.0
"""A helper that has not answered after this long is stopped (the map goes on here)."""

_QUERIES = frozenset({"ucb", "mean_std", "predict", "average_mean", "grid", "data",
                      "changed_tiles", "tile_grid", "tile_ids", "max_points"})
"""What the helper answers about its map (methods, or properties when called without
arguments: `tile_ids`, `max_points`)."""


@dataclass(frozen=True)
class BeliefSpec:
    """Everything a belief map is built from, its training set already drawn."""

    cfg: BeliefConfig
    map_cfg: MapConfig
    points: tuple[BeliefPointConfig, ...]
    xy: FloatArray
    target: FloatArray
    display_grid: int
    backend: str | None

    def build(self) -> BeliefMap:
        return BeliefMap(self.cfg, self.map_cfg, self.points, None, self.display_grid,
                         self.backend, samples=(self.xy, self.target))


class BeliefProcess:
    """A helper process that holds one belief map at a time (a mission's, made anew at each
    reset: the newest `RemoteBeliefMap` is the one it serves). Thread-safe: a request and its
    answer are one exchange under a lock (a server's viewer may read the belief while the
    mission steps)."""

    def __init__(self, helper: HelperProcess) -> None:
        self._helper = helper
        self._lock = threading.Lock()
        self._unanswered = 0
        """Updates sent whose answers have not been read (read before the next request)."""
        self._state: tuple[int, int] = (0, 0)
        """(version, n) of the helper's map after the last update answered."""
        self._error: tuple[str, str] | None = None
        """An update the helper's map refused (raised at the next request)."""
        self.generation = 0
        """Which map the helper holds (one more at each `serve`)."""
        self._finalizer = weakref.finalize(self, helper.stop)

    @classmethod
    def start(cls) -> BeliefProcess | None:
        """A new helper (None if it cannot be started: the maps then stay here)."""
        helper = HelperProcess.start("sar_viz.estimator.belief_helper", ("hello", None),
                                     "belief map", _log)
        return None if helper is None else cls(helper)

    @property
    def alive(self) -> bool:
        return self._helper.alive

    @property
    def pid(self) -> int | None:
        return self._helper.pid if self._helper.alive else None

    def close(self) -> None:
        """Stop the helper (also done when this object is collected, and at exit)."""
        self._finalizer()

    def belief_map(self, cfg: BeliefConfig, map_cfg: MapConfig,
                   points: Sequence[BeliefPointConfig], rng: np.random.Generator,
                   display_grid: int = 100, backend: str | None = None
                   ) -> BeliefMap | RemoteBeliefMap:
        """A belief map as `BeliefMap(cfg, map_cfg, points, rng, ...)` would be (the same draws
        from `rng`), held by the helper; a `BeliefMap` here if the map is small enough for the
        exact GP (`uses_local_gp`) or the helper is gone."""
        pts = tuple(points)
        xy, target = BeliefMap.initial_samples(pts, cfg.samples_per_point, rng)
        spec = BeliefSpec(cfg, map_cfg, pts, xy, target, display_grid, backend)
        if not self.alive or not uses_local_gp(map_cfg, cfg.cell_m, backend):
            return spec.build()
        return RemoteBeliefMap(self, spec)

    # ------------------------------------------------------------------ the exchanges

    def serve(self, spec: BeliefSpec) -> int | None:
        """Make the helper hold a new map built from `spec`; its generation (None: the helper
        failed)."""
        with self._lock:
            try:  # the earlier map's updates end first: their errors are not the new map's
                if not self._drain():
                    return None
            except (ValueError, RuntimeError):
                pass
            self.generation += 1
            if not self._post(("init", spec)):
                return None
            return self.generation

    def update(self, generation: int, xy: FloatArray) -> bool:
        """Send "no subject" data to the map of `generation` without waiting; False if that
        map is not the helper's (anymore) or the helper failed."""
        with self._lock:
            return generation == self.generation and self._post(("add", xy))

    def state(self, generation: int) -> tuple[int, int] | None:
        """(version, n) of the map of `generation` once every update sent is done (None: not
        the helper's map, or the helper failed)."""
        with self._lock:
            if generation != self.generation or not self._drain():
                return None
            return self._state

    def query(self, generation: int, name: str, args: tuple[Any, ...]) -> tuple[bool, Any]:
        """(True, the answer of `name(*args)` on the helper's map), or (False, None) when the
        map of `generation` is not the helper's or the helper failed. An error the map raised
        is raised here (ValueError as such, others as RuntimeError)."""
        if name not in _QUERIES:
            raise ValueError(f"not a belief map query: {name!r}")
        with self._lock:
            if generation != self.generation or not self._drain():
                return False, None
            answer = self._helper.ask(("call", (name, args)), "answer", HELPER_TIMEOUT_S)
            if answer is None:
                return False, None
            ok, value = answer
            if not ok:
                _raise(name, value)
            return True, value

    def peak_rss_mb(self) -> float | None:
        """The helper's peak resident memory so far [MB] (None: it is gone)."""
        with self._lock:
            if not self._drain():
                return None
            answer = self._helper.ask(("peak_rss", None), "answer", HELPER_TIMEOUT_S)
            return None if answer is None else float(answer[1])

    def _post(self, message: tuple[str, Any]) -> bool:
        if not self._helper.send(message):
            return False
        self._unanswered += 1
        return True

    def _drain(self) -> bool:
        """Read the answers of the updates sent; False if the helper failed. An update the map
        refused is raised (once)."""
        while self._unanswered:
            answer = self._helper.receive("updated", HELPER_TIMEOUT_S)
            if answer is None:
                return False
            self._unanswered -= 1
            ok, value = answer
            if ok:
                self._state = value
            elif self._error is None:
                self._error = value
        if self._error is not None:
            error, self._error = self._error, None
            _raise("add_no_subject", error)
        return True


def _raise(name: str, error: tuple[str, str]) -> None:
    kind, message = error
    if kind == "ValueError":
        raise ValueError(message)
    raise RuntimeError(f"belief map {name}: {kind}: {message}")


class RemoteBeliefMap:
    """A `BeliefMap` whose state lives in a `BeliefProcess` (the same methods and answers;
    its `gp` is not reachable from here)."""

    def __init__(self, host: BeliefProcess, spec: BeliefSpec) -> None:
        self.cfg = spec.cfg
        self.points = spec.points
        self.backend = spec.backend or DEFAULT_BACKEND
        """As `BeliefMap.backend`."""
        self.initial_xy, self.initial_target = spec.xy, spec.target
        self._spec = spec
        self._host = host
        self._sent: list[FloatArray] = []
        """Every "no subject" batch sent, to rebuild the map here if the helper fails."""
        self._local: BeliefMap | None = None
        self._rebuild_lock = threading.Lock()
        self._grid: BeliefGrid | None = None
        generation = host.serve(spec)
        self._generation = -1 if generation is None else generation

    @property
    def in_helper(self) -> bool:
        """The map is the helper's (False: it went on in this process)."""
        return self._local is None

    @property
    def gp(self) -> Any:
        raise AttributeError("the belief map's GP lives in its helper process "
                             "(Mission(belief_process=False) keeps it in this one)")

    def _here(self) -> BeliefMap:
        """The map in this process, rebuilt from what the helper was sent (once)."""
        with self._rebuild_lock:
            return self._rebuild()

    def _rebuild(self) -> BeliefMap:
        if self._local is None:
            if self._host.alive and self._host.generation != self._generation:
                _log.info("an earlier mission's belief map (its helper now holds a newer one) "
                          "continues in this process")
            else:
                _log.warning("the belief map continues in this process: its tracked variances "
                             "start afresh, so the mission's records may differ from an "
                             "uninterrupted run's in round-off")
            self._local = self._spec.build()
            for xy in self._sent:
                self._local.add_no_subject(xy)
            self._sent = []
        return self._local

    def _query(self, name: str, *args: Any) -> Any:
        if self._local is None:
            ok, value = self._host.query(self._generation, name, args)
            if ok:
                return value
        attr = getattr(self._here(), name)
        return attr(*args) if callable(attr) else attr

    # ------------------------------------------------------------ BeliefMap's interface

    def _state(self) -> tuple[int, int]:
        """(version, n) once every update sent is learnt."""
        if self._local is None:
            state = self._host.state(self._generation)
            if state is not None:
                return state
        here = self._here()
        return here.version, here.n

    @property
    def version(self) -> int:
        return self._state()[0]

    @property
    def n(self) -> int:
        return self._state()[1]

    @property
    def max_points(self) -> int:
        return int(self._query("max_points"))

    @property
    def tile_ids(self) -> list[TileId]:
        return list(self._query("tile_ids"))

    def add_no_subject(self, xy: ArrayLike) -> None:
        """As `BeliefMap.add_no_subject`, learnt by the helper while this process goes on."""
        pts = np.array(as_points(xy, "xy"), dtype=np.float64)  # a bad batch is refused here
        # under the rebuild's lock: a viewer's call that finds the helper gone rebuilds the
        # map from `_sent`, which must then hold every batch the helper was sent
        with self._rebuild_lock:
            if self._local is None and self._host.update(self._generation, pts):
                self._sent.append(pts)
                return
        self._here().add_no_subject(pts)

    def data(self) -> tuple[FloatArray, FloatArray]:
        return self._query("data")  # type: ignore[no-any-return]

    def predict(self, xy: ArrayLike) -> tuple[FloatArray, FloatArray]:
        return self._query("predict", as_points(xy, "xy"))  # type: ignore[no-any-return]

    def mean_std(self, xy: ArrayLike) -> tuple[FloatArray, FloatArray]:
        return self._query("mean_std", as_points(xy, "xy"))  # type: ignore[no-any-return]

    def ucb(self, xy: ArrayLike, alpha_b: float) -> FloatArray:
        return self._query("ucb", as_points(xy, "xy"), float(alpha_b))  # type: ignore[no-any-return]

    def average_mean(self, xs: ArrayLike | None = None, ys: ArrayLike | None = None) -> float:
        return float(self._query("average_mean", xs, ys))

    def grid(self) -> BeliefGrid:
        """As `BeliefMap.grid` (fetched once per version)."""
        version = self.version
        if self._grid is None or self._grid.version != version:
            self._grid = self._query("grid")
        assert self._grid is not None
        return self._grid

    def changed_tiles(self, since_version: int) -> list[TileId]:
        return self._query("changed_tiles", int(since_version))  # type: ignore[no-any-return]

    def tile_grid(self, tile: TileId) -> TileGrid:
        return self._query("tile_grid", tile)  # type: ignore[no-any-return]


# ------------------------------------------------------------------------ the helper's side


def helper_main(conn: multiprocessing.connection.Connection) -> None:
    """The helper's loop: hold the map it is sent (`init`), learn what it is sent (`add`),
    answer queries (`call`), in order, until told to stop or the pipe closes."""
    ignore_the_parents_signals()
    try:
        conn.recv()  # hello
        belief: BeliefMap | None = None
        while True:
            kind, payload = conn.recv()
            if kind == "stop":
                return
            if kind in ("init", "add"):
                try:
                    if kind == "init":
                        belief = payload.build()
                    else:
                        assert belief is not None, "no map to learn"
                        belief.add_no_subject(payload)
                    conn.send(("updated", (True, (belief.version, belief.n))))
                except Exception as exc:  # the parent raises it at its next request
                    conn.send(("updated", (False, (type(exc).__name__, str(exc)))))
            elif kind == "call":
                name, args = payload
                try:
                    if name not in _QUERIES or belief is None:
                        raise ValueError(f"not a belief map query: {name!r}")
                    attr = getattr(belief, name)
                    conn.send(("answer", (True, attr(*args) if callable(attr) else attr)))
                except Exception as exc:
                    conn.send(("answer", (False, (type(exc).__name__, str(exc)))))
            elif kind == "peak_rss":
                conn.send(("answer", (True, own_peak_rss_mb())))
    except (EOFError, OSError, KeyboardInterrupt):
        return
