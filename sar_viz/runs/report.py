"""Deprecated: the names this module held before it was split by job, importable from here
for one release (with a DeprecationWarning). Import them from their modules:

Where each lives now:
  run directories (lock, next free directory, writer, summary)  `sar_viz.runs.rundir`
  metrics.csv (columns, a step's row, reading it back)           `sar_viz.runs.metrics_csv`
  a run's plots/ (paper Fig. 5 panels)                           `sar_viz.runs.plots`
  a steered run's commands.jsonl                                 `sar_viz.runs.command_log`
  file helpers (`write_text_in`, files replaced atomically)      `sar_viz.runs.files`
  the static folder of `sar-viz export`                          `sar_viz.runs.export`
  an experiment's table and panels, a sweep's plots              `sar_viz.sweeps.experiment`,
                                                                 `sar_viz.sweeps.plots`
"""

from __future__ import annotations

import warnings

from sar_viz.runs.command_log import COMMANDS_NAME, CommandLogWriter, read_commands
from sar_viz.runs.export import EXPORT_FILES, write_export
from sar_viz.runs.files import replaced_atomically, write_text_in
from sar_viz.runs.metrics_csv import metrics_columns, metrics_row, read_metrics
from sar_viz.runs.plots import write_plots
from sar_viz.runs.rundir import (
    LOCK_NAME,
    RUN_FILES,
    RunDirError,
    RunDirLock,
    RunSummary,
    RunWriter,
    event_dict,
    fresh_run_dir,
    holds_run,
)

__all__ = ["COMMANDS_NAME", "EXPORT_FILES", "LOCK_NAME", "RUN_FILES", "CommandLogWriter",
           "RunDirError", "RunDirLock", "RunSummary", "RunWriter", "event_dict", "fresh_run_dir",
           "holds_run", "metrics_columns", "metrics_row", "read_commands", "read_metrics",
           "replaced_atomically", "write_export", "write_plots", "write_text_in"]

warnings.warn("sar_viz.runs.report is split by job (run directories in sar_viz.runs.rundir, "
              "metrics.csv in .metrics_csv, plots in .plots, commands.jsonl in .command_log, "
              "file helpers in .files, the export folder in .export); this module is "
              "deprecated", DeprecationWarning, stacklevel=2)
