"""Run directories: metrics.csv, events.jsonl, summary.json, scenario.toml and plots/ (and a
steered run's commands.jsonl); the static folder `sar-viz export` writes.

Rows are written and flushed as the run goes, so an interrupted run keeps what it did; `close()`
writes the summary and says whether the run was interrupted. Plots (paper Fig. 5 panels) are
drawn with matplotlib's non-interactive Agg backend from the CSV columns.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import stat
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from sar_viz.config import Scenario
from sar_viz.kinds import profile
from sar_viz.loop import Observer
from sar_viz.record import MissionView, StepRecord
from sar_viz.runs.steering import (
    ScheduledCommand,
    SteeringError,
    command_from_json,
    command_to_json,
)
from sar_viz.summary import COMPARISON_STEPS, MissionMetrics


def metrics_columns(scenario: Scenario) -> list[str]:
    """CSV columns: the fixed ones, one lateral-slope column per walking robot (the bipeds),
    then timings, tasks and automaton states."""
    walkers = [r.id for r in scenario.robots if profile(r.kind).walks_on_terrain]
    return (
        ["step", "t_s", "avg_belief", "avg_terrain_std", "n_terrain_points", "n_belief_points"]
        + [f"lateral_slope_{b}" for b in walkers]
        + ["mpc_status", "mpc_ms", "tick_ms"]
        + [f"task_{r.id}" for r in scenario.robots]
        + [f"automaton_{s.id}" for s in scenario.subjects]
    )


def metrics_row(record: StepRecord) -> dict[str, Any]:
    row: dict[str, Any] = {
        "step": record.step,
        "t_s": round(record.t_s, 6),
        "avg_belief": record.metrics.avg_belief,
        "avg_terrain_std": record.metrics.avg_terrain_std,
        "n_terrain_points": record.metrics.n_terrain_points,
        "n_belief_points": record.metrics.n_belief_points,
        "mpc_status": record.mpc_status,
        "mpc_ms": round(record.stage_ms.get("mpc", 0.0), 3),
        "tick_ms": round(record.stage_ms.get("tick", 0.0), 3),
    }
    for robot in record.robots:
        if profile(robot.kind).walks_on_terrain:
            row[f"lateral_slope_{robot.id}"] = robot.lateral_slope
        row[f"task_{robot.id}"] = robot.task
    for subject in record.subjects:
        row[f"automaton_{subject.id}"] = subject.automaton_state
    return row


class RunDirError(OSError):
    """A run directory that cannot be used now; the message is one line naming it and why."""


RUN_FILES = ("metrics.csv", "events.jsonl", "summary.json", "scenario.toml", "plots",
             "statelog.bin", "commands.jsonl")
"""What a run writes into its directory (and what `--overwrite` replaces; nothing else is
touched)."""
LOCK_NAME = ".sar_viz-run.lock"
"""Held (with the writer's pid) while a run writes its directory."""


def holds_run(out_dir: Path) -> bool:
    """The directory holds (part of) an earlier run."""
    return any((Path(out_dir) / name).exists() for name in RUN_FILES[:3])


def fresh_run_dir(base: Path) -> Path:
    """`base`, or `base-2`, `base-3`, ... : the first that holds no run and is not locked, so
    rerunning a command with a default output folder just works."""
    candidate, k = Path(base), 1
    while holds_run(candidate) or (candidate / LOCK_NAME).exists():
        k += 1
        candidate = Path(f"{base}-{k}")
    return candidate


class RunDirLock:
    """An exclusive claim on a run directory: a lock file created with O_EXCL holding the pid.

    A lock left by a process that no longer exists (killed with SIGKILL) is taken over."""

    def __init__(self, out_dir: Path) -> None:
        self.path = Path(out_dir) / LOCK_NAME
        self._held = False

    def acquire(self) -> None:
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                pid = self._owner()
                if pid is not None and _alive(pid):
                    raise RunDirError(
                        f"{self.path.parent}: another run (pid {pid}) is writing this "
                        "directory; choose another --out") from None
                self.path.unlink(missing_ok=True)  # stale: its writer is gone
                continue
            with os.fdopen(fd, "w") as f:
                f.write(f"{os.getpid()}\n")
            self._held = True
            return
        raise RunDirError(f"{self.path.parent}: could not lock the directory")

    def _owner(self) -> int | None:
        try:
            return int(self.path.read_text().strip() or "0") or None
        except (OSError, ValueError):
            return None

    def release(self) -> None:
        if self._held:
            self.path.unlink(missing_ok=True)
            self._held = False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def event_dict(event: Any) -> dict[str, Any]:
    return {k: v for k, v in asdict(event).items() if v is not None}


@dataclass
class RunSummary:
    """What summary.json holds; filled in by `RunWriter` as records arrive."""

    scenario: str
    seed: int
    options: dict[str, Any]
    steps_run: int = 0
    subjects: dict[str, dict[str, Any]] = field(default_factory=dict)
    mission_complete: bool = False
    interrupted: bool = False
    stop_signal: str | None = None
    """The signal that ended an interrupted run (SIGINT, SIGTERM, SIGHUP)."""
    terrain_std_initial: float | None = None
    terrain_std_final: float | None = None
    terrain_std_reduction: float | None = None
    """(initial - final) / initial of the average terrain std."""
    terrain_std_reduction_at_200: float | None = None
    mean_abs_lateral_slope: dict[str, float | None] = field(default_factory=dict)
    avg_belief_initial: float | None = None
    avg_belief_final: float | None = None
    tick_ms_p50: float | None = None
    tick_ms_p99: float | None = None


class RunWriter(Observer):
    """Writes one run directory incrementally; a loop observer (`sar_viz.loop`), or a context
    manager fed with `write(record)`."""

    def __init__(self, out_dir: Path, scenario: Scenario, scenario_toml: str, seed: int,
                 options: dict[str, Any], overwrite: bool = False, plots: bool = False) -> None:
        """Claims `out_dir` for this run: RunDirError if another run is writing it, or if it
        holds an earlier run and `overwrite` is False (with it, the earlier run's files are
        replaced; nothing else in the directory is touched). `plots`: `close()` draws the
        plots/ panels of a run that was not interrupted."""
        self.plots = plots
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._lock = RunDirLock(self.out_dir)
        self._lock.acquire()
        try:
            if holds_run(self.out_dir):
                if not overwrite:
                    raise RunDirError(f"{self.out_dir}: holds an earlier run; pass --overwrite "
                                      "to replace it, or choose another --out")
                for name in RUN_FILES:
                    old = self.out_dir / name
                    if old.is_dir():
                        shutil.rmtree(old)
                    else:
                        old.unlink(missing_ok=True)
        except BaseException:
            self._lock.release()
            raise
        (self.out_dir / "scenario.toml").write_text(scenario_toml)
        self._columns = metrics_columns(scenario)
        self._csv_file = open(self.out_dir / "metrics.csv", "w", newline="")  # noqa: SIM115
        self._csv = csv.DictWriter(self._csv_file, fieldnames=self._columns)
        self._csv.writeheader()
        self._events_file = open(self.out_dir / "events.jsonl", "w")  # noqa: SIM115
        self.summary = RunSummary(scenario=scenario.name, seed=seed, options=options)
        self.metrics = MissionMetrics(scenario)
        """The run's summary figures, computed where every other summary computes them."""
        self.summary.subjects = self.metrics.subject_dicts()

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        # any exception cut the run short: the summary says it did not run to its end
        self.close(interrupted=exc_type is not None)

    # -- observer ---------------------------------------------------------------------------------
    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        self.write(record)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        self.write(record)

    def on_end(self, mission: MissionView, interrupted: bool) -> None:
        self.close(interrupted=interrupted)

    # -- writing ----------------------------------------------------------------------------------
    def write(self, record: StepRecord) -> None:
        self._csv.writerow(metrics_row(record))
        self._csv_file.flush()
        for event in record.events:
            self._events_file.write(json.dumps(event_dict(event)) + "\n")
        self._events_file.flush()
        self.metrics.add(record)

    def close(self, interrupted: bool = False, stop_signal: str | None = None) -> RunSummary:
        """Write summary.json (and the plots), then let other runs use the directory."""
        if self._csv_file.closed:
            return self.summary
        s, m = self.summary, self.metrics
        s.interrupted = interrupted
        s.stop_signal = stop_signal
        s.steps_run = m.steps_run
        s.subjects = m.subject_dicts()
        s.mission_complete = m.complete_at_end
        if m.terrain_std:
            s.terrain_std_initial, s.terrain_std_final = m.terrain_std[0], m.terrain_std[-1]
            s.avg_belief_initial, s.avg_belief_final = m.belief[0], m.belief[-1]
        s.terrain_std_reduction = m.std_reduction()
        s.terrain_std_reduction_at_200 = m.std_reduction_at(COMPARISON_STEPS)
        s.mean_abs_lateral_slope = m.mean_abs_lateral_slope()
        if m.tick_ms:
            s.tick_ms_p50, s.tick_ms_p99 = m.tick_p50_p99()
        self._csv_file.close()
        self._events_file.close()
        try:
            (self.out_dir / "summary.json").write_text(json.dumps(asdict(s), indent=2) + "\n")
            if self.plots and not interrupted:
                write_plots(self.out_dir)
        finally:
            self._lock.release()
        return s


def _runs(values: list[str]) -> list[tuple[int, int, str]]:
    """Run-length encoding: (start index, length, value)."""
    runs: list[tuple[int, int, str]] = []
    for i, v in enumerate(values):
        if runs and runs[-1][2] == v:
            runs[-1] = (runs[-1][0], runs[-1][1] + 1, v)
        else:
            runs.append((i, 1, v))
    return runs


def read_metrics(path: Path) -> dict[str, list[Any]]:
    """Columns of a metrics.csv, numbers parsed where they parse."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    columns: dict[str, list[Any]] = {}
    for row in rows:
        for key, value in row.items():
            columns.setdefault(key, []).append(_parse(value))
    return columns


def _parse(value: str) -> Any:
    try:
        return int(value)
    except ValueError:
        pass
    try:
        return float(value)
    except ValueError:
        return value


def write_plots(run_dir: Path) -> list[Path]:
    """PNG panels like the paper's Fig. 5 from a run directory's metrics.csv."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    cols = read_metrics(run_dir / "metrics.csv")
    plots = run_dir / "plots"
    plots.mkdir(exist_ok=True)
    written: list[Path] = []
    steps = cols.get("step", [])

    def save(fig: Any, name: str) -> None:
        path = plots / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    for key, label, name in (
        ("avg_belief", "average belief", "avg_belief.png"),
        ("avg_terrain_std", "average terrain std [m]", "terrain_std.png"),
    ):
        fig, ax = plt.subplots(figsize=(5, 3))
        ax.plot(steps, cols.get(key, []), color="tab:green")
        ax.set_xlabel("step")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        save(fig, name)

    fig, ax = plt.subplots(figsize=(5, 3))
    for key in cols:
        if key.startswith("lateral_slope_"):
            ax.plot(steps, cols[key], label=key.removeprefix("lateral_slope_"))
    ax.set_xlabel("step")
    ax.set_ylabel("|lateral slope|")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, "lateral_slopes.png")

    task_keys = [k for k in cols if k.startswith("task_")]
    auto_keys = [k for k in cols if k.startswith("automaton_")]
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 4), sharex=True)
    names = sorted({str(v) for k in task_keys for v in cols[k]})
    colour = {n: plt.get_cmap("tab10")(i % 10) for i, n in enumerate(names)}
    for row, key in enumerate(task_keys):
        for start, length, value in _runs([str(v) for v in cols[key]]):
            axes[0].barh(row, length, left=steps[start], color=colour[value], linewidth=0)
    axes[0].set_yticks(range(len(task_keys)), [k.removeprefix("task_") for k in task_keys])
    handles = [Rectangle((0, 0), 1, 1, color=colour[n]) for n in names]
    axes[0].legend(handles, names, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    axes[0].set_title("tasks and automaton states", fontsize=9)
    for key in auto_keys:
        axes[1].step(steps, cols[key], where="post", label=key.removeprefix("automaton_"))
    axes[1].set_xlabel("step")
    axes[1].set_ylabel("automaton state")
    axes[1].legend(fontsize=7)
    save(fig, "timeline.png")
    return written


def write_experiment(out: Path, scenario_name: str, results: list[Any], table: str) -> None:
    """An experiment directory: table.md, runs.csv (one row per run) and figure panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(f"# {scenario_name}\n\n{table}\n")
    scalar = [k for k, v in asdict(results[0]).items() if not isinstance(v, (list, tuple))]
    with open(out / "runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=scalar)
        w.writeheader()
        for r in results:
            w.writerow({k: getattr(r, k) for k in scalar})

    def curves(variant: str, attr: str) -> Any:
        return np.array([getattr(r, attr) for r in results if r.variant == variant])

    for attr, label, name in (("belief_curve", "average belief", "belief_conflict.png"),
                              ("terrain_std_curve", "average terrain std [m]", "terrain_std.png")):
        fig, ax = plt.subplots(figsize=(5, 3))
        for variant, colour in (("full", "tab:green"), ("no_conflict", "tab:red")):
            c = curves(variant, attr)
            if len(c) == 0:
                continue
            mean, sd = c.mean(axis=0), c.std(axis=0)
            ax.plot(mean, color=colour, label=variant)
            ax.fill_between(range(len(mean)), mean - sd, mean + sd, color=colour, alpha=0.2)
        ax.set_xlabel("step")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
    variants = [v for v in ("full", "no_traversability", "no_slope_cost", "no_terrain")
                if any(r.variant == v for r in results)]
    fig, ax = plt.subplots(figsize=(5.5, 3))
    data = [[r.mean_lateral_slope for r in results if r.variant == v] for v in variants]
    ax.boxplot(data)
    ax.set_xticks(range(1, len(variants) + 1), variants, fontsize=7)
    ax.set_ylabel("mean |lateral slope|")
    fig.tight_layout()
    fig.savefig(out / "lateral_slopes.png", dpi=110)
    plt.close(fig)


# -- one file written on a browser's behalf ---------------------------------------------------


def write_text_in(folder: Path, name: str, text: str, *, overwrite: bool = False) -> Path:
    """Write `text` (UTF-8) to the file `name` directly inside `folder`, and nowhere else.

    For a name that came from a browser (`sar-viz serve`'s `Save scenario`): `name` must be a
    bare file name (no separator, not `.` / `..`); the file is opened without following a
    symlink (`O_NOFOLLOW`: a link planted in the folder cannot send the write elsewhere),
    created only if absent unless `overwrite`, and must be a regular file (a FIFO or a device
    is refused, not blocked on). Raises ValueError for a bad name, FileExistsError, or OSError.
    """
    if not name or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise ValueError(f"{name[:60]!r} is not a bare file name")
    path = folder.resolve(strict=True) / name
    flags = (os.O_WRONLY | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
             | getattr(os, "O_NONBLOCK", 0) | (os.O_TRUNC if overwrite else os.O_EXCL))
    fd = os.open(path, flags, 0o644)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(f"{name!r} is not a regular file")
        data = text.encode("utf-8")
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
    finally:
        os.close(fd)
    return path


# -- a steered run's commands (sar_viz.runs.steering) --------------------------------------------------

COMMANDS_NAME = "commands.jsonl"
"""A steered run's commands, one JSON object a line: `{"step", "command", "args"}`."""


class CommandLogWriter:
    """Writes commands.jsonl as the commands come (flushed line by line, like the rows)."""

    def __init__(self, out_dir: Path) -> None:
        self.path = Path(out_dir) / COMMANDS_NAME
        self._file = open(self.path, "w")  # noqa: SIM115 (closed by close())
        self.count = 0

    def write(self, entry: ScheduledCommand) -> None:
        self._file.write(command_to_json(entry) + "\n")
        self._file.flush()
        self.count += 1

    def close(self) -> None:
        self._file.close()


def read_commands(path: Path) -> list[ScheduledCommand]:
    """A commands.jsonl (or a run directory holding one); SteeringError, one line naming the
    file and the line, for anything that is not a list of valid commands."""
    path = Path(path)
    if path.is_dir():
        path = path / COMMANDS_NAME
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SteeringError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SteeringError(f"{path}: cannot read it ({getattr(exc, 'strerror', None) or exc})"
                            ) from None
    entries: list[ScheduledCommand] = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            entry = command_from_json(line)
        except SteeringError as exc:
            raise SteeringError(f"{path}: line {number}: {exc}") from None
        if entries and entry.step < entries[-1].step:
            raise SteeringError(f"{path}: line {number}: step {entry.step} comes after step "
                                f"{entries[-1].step} (commands are listed in the order given)")
        entries.append(entry)
    return entries


# -- the static folder of `sar-viz export` --------------------------------------------------------

EXPORT_FILES = ("index.html", "mission.viser")
"""What an export writes (and replaces in a folder that holds an earlier export)."""


def write_export(out_dir: Path, client_html: Path, head_script: str,
                 recording: bytes) -> dict[str, int]:
    """Write a static viewer folder: `index.html` (the viewer page `client_html` with
    `head_script` run first in its <head>) and `mission.viser` (the recording). The folder may
    be new, empty or hold an earlier export; RunDirError if it holds anything else (the export
    never deletes what it did not write). Returns each file's size in bytes."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise RunDirError(f"{out_dir}: exists and is not a directory")
    if out_dir.is_dir():
        other = sorted(p.name for p in out_dir.iterdir() if p.name not in EXPORT_FILES)
        if other:
            raise RunDirError(f"{out_dir}: holds other files ({', '.join(other[:3])}); choose "
                              "a new or empty --out")
    try:
        page = client_html.read_text()
    except OSError as exc:
        raise RunDirError(f"{client_html}: cannot read viser's client ({exc.strerror or exc})"
                          ) from None
    head = page.find("<head>")
    if head < 0:
        raise RunDirError(f"{client_html}: no <head> in viser's client page")
    head += len("<head>")
    page = page[:head] + head_script + page[head:]
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "index.html").write_text(page)
    (out_dir / "mission.viser").write_bytes(recording)
    return {name: (out_dir / name).stat().st_size for name in EXPORT_FILES}


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_") or "axis"


def write_sweep_plots(plots: Path, effects: dict[str, dict[str, list[tuple[str, float, float]]]],
                      heatmap: tuple[str, list[str], str, list[str],
                                     dict[str, list[list[float]]]] | None) -> list[Path]:
    """A sweep's panels: per axis, each metric's mean and 95 % CI against the axis's values
    (`effect_<axis>.png`); for a two-axis grid, a heatmap per metric (`heatmap_<metric>.png`).
    `effects`: axis -> metric label -> [(value label, mean, CI half-width)];
    `heatmap`: (axis A, A's labels, axis B, B's labels, metric label -> mean[a][b])."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    plots = Path(plots)
    plots.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for axis, metrics in effects.items():
        n = len(metrics)
        cols = min(3, n)
        rows = -(-n // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
        for ax, (label, points) in zip(axes.flat, metrics.items(), strict=False):
            x = np.arange(len(points))
            mean = np.array([p[1] for p in points], float)
            half = np.nan_to_num(np.array([p[2] for p in points], float))
            ax.errorbar(x, mean, yerr=half, fmt="o-", capsize=3, color="tab:blue")
            ax.set_xticks(x, [p[0] for p in points], fontsize=7, rotation=20)
            ax.set_title(label, fontsize=9)
            ax.set_xlabel(axis, fontsize=8)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        fig.tight_layout()
        path = plots / f"effect_{_slug(axis)}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    if heatmap is not None:
        a_key, a_labels, b_key, b_labels, grids = heatmap
        for label, grid in grids.items():
            data = np.array(grid, float)
            fig, ax = plt.subplots(figsize=(1.2 * len(b_labels) + 2.5, 0.8 * len(a_labels) + 2))
            image = ax.imshow(np.ma.masked_invalid(data), cmap="viridis", aspect="auto")
            ax.set_xticks(range(len(b_labels)), b_labels, fontsize=8)
            ax.set_yticks(range(len(a_labels)), a_labels, fontsize=8)
            ax.set_xlabel(b_key)
            ax.set_ylabel(a_key)
            ax.set_title(label, fontsize=9)
            for i in range(data.shape[0]):
                for j in range(data.shape[1]):
                    if np.isfinite(data[i, j]):
                        ax.text(j, i, f"{data[i, j]:.3g}", ha="center", va="center",
                                fontsize=7, color="white")
            fig.colorbar(image, ax=ax)
            fig.tight_layout()
            path = plots / f"heatmap_{_slug(label)}.png"
            fig.savefig(path, dpi=100)
            plt.close(fig)
            written.append(path)
    return written
