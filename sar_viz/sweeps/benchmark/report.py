"""leaderboard.md: the leaderboard as readable tables, one section per scenario, with the seeds,
the step limit and the command that made it."""

from __future__ import annotations

import math

from sar_viz.sweeps.benchmark.leaderboard import FIGURES, Entry, Estimate, Figure
from sar_viz.sweeps.benchmark.suite import REFERENCE, Suite

__all__ = ["leaderboard_markdown", "seeds_text"]

MAX_FAILURES_LISTED = 20


def seeds_text(seeds: tuple[int, ...]) -> str:
    """`0-9 (10 seeds)`, `0, 3, 7-9 (5 seeds)`: runs of consecutive seeds as ranges."""
    parts: list[str] = []
    ordered = sorted(seeds)
    start = prev = ordered[0]
    for s in [*ordered[1:], None]:
        if s is not None and s == prev + 1:
            prev = s
            continue
        parts.append(str(start) if start == prev else f"{start}-{prev}")
        if s is not None:
            start = prev = s
    return f"{', '.join(parts)} ({_count(len(seeds), 'seed')})"


def _count(n: int, what: str) -> str:
    return f"{n} {what}{'s' if n != 1 else ''}"


def _num(value: float, digits: int) -> str:
    return "-" if math.isnan(value) else f"{value:.{digits}f}".replace("-", "\u2212")


def _cell(f: Figure, e: Estimate, difference: bool = False) -> str:
    if math.isnan(e.value):
        return f"- (0 of {e.n})" if f.kind == "rate" else "-"
    value = _num(e.value, f.digits)
    if difference and e.value > 0:
        value = "+" + value
    interval = "" if math.isnan(e.low) else \
        f" [{_num(e.low, f.digits)}, {_num(e.high, f.digits)}]"
    if f.kind == "rate" and not difference:
        count = f" ({round(e.value * e.n)} of {e.n})"
    else:
        count = f" (n = {e.n})" if f.kind == "median" or difference else ""
    return f"{value}{interval}{count}"


def _table(entries: list[Entry], differences: bool) -> list[str]:
    head = ["method", "runs", *(f.label for f in FIGURES)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for entry in entries:
        if differences and entry.diffs is None:
            continue
        values = entry.diffs if differences and entry.diffs is not None else entry.figures
        cells = [entry.method.label, str(entry.runs),
                 *(_cell(f, values[f.name], differences) for f in FIGURES)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def leaderboard_markdown(suite: Suite, entries: list[Entry], failures: list[str],
                         command: str, interrupted: bool = False) -> str:
    """The whole of leaderboard.md."""
    steps = f"{suite.steps} per run" if suite.steps is not None else \
        "each scenario's mission.max_steps"
    lines = [f"# Benchmark: {suite.description or suite.source}", "",
             f"Suite `{suite.source}`: {_count(len(suite.scenarios), 'scenario')} x "
             f"{_count(len(suite.methods), 'method')} x seeds {seeds_text(suite.seeds)}; "
             f"steps: {steps} (a run stops when its "
             f"mission is complete). Reference: {REFERENCE.label}.", "",
             f"Command: `{command}`", ""]
    if interrupted:
        lines += ["**Interrupted**: the figures are over the runs done so far; `--resume` "
                  "continues.", ""]
    lines += ["Each cell: estimate [95 % interval] (count). Rates: the share of runs, Wilson "
              "interval. Medians: over the runs where it happened (n of them), order-statistic "
              "interval (none below 6 values). Means: Student-t interval. Differences: this "
              f"method - {REFERENCE.label} over the seeds both ran (paired by seed; n seeds): "
              "a rate's with Newcombe's interval, a median's and a mean's from the per-seed "
              "differences. docs/benchmark.md says how each figure is measured.", ""]
    for scenario in suite.scenarios:
        own = [e for e in entries if e.scenario == scenario.label]
        lines += [f"## {scenario.label}", "",
                  f"{scenario.scenario.description} ({scenario.origin}).", "",
                  *_table(own, differences=False), ""]
        if any(e.diffs is not None for e in own):
            lines += [f"Differences to {REFERENCE.label} (paired by seed):", "",
                      *_table(own, differences=True), ""]
    if failures:
        lines += [f"## Failed runs ({len(failures)})", "", "Left out of the figures; "
                  "`--resume` runs them again.", ""]
        lines += [f"- {f}" for f in failures[:MAX_FAILURES_LISTED]]
        if len(failures) > MAX_FAILURES_LISTED:
            lines.append(f"- ... and {len(failures) - MAX_FAILURES_LISTED} more (runs.csv)")
        lines.append("")
    return "\n".join(lines)
