"""Benchmarks of search x motion policies over scenarios (`sar-viz benchmark SUITE`): a preset
sweep whose cells are (scenario, method) pairs, run by the sweep engine, summarised as a
leaderboard with 95 % intervals and differences to the paper's planner paired by seed.

The modules, one job each:
  `suite`        the suite file: scenarios, methods, seeds, steps, checked (`load_suite`)
  `generated`    a suite's generated scenarios, through `sar_viz.generate`
  `measure`      one run measured from its StepRecords (`run_method`)
  `leaderboard`  the figures, intervals and paired differences, from runs.csv's rows
  `report`       leaderboard.md
  `plots`        plots/leaderboard_<scenario>
  `run`          the runs on a backend, then the files (`run_benchmark`)
docs/benchmark.md has the format and how each figure is computed.
"""
