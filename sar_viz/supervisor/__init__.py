"""The supervisor role: each subject's automaton (`scltl`), environment observations and task
allocation (`tasks`), driven by what the robots report (`supervisor`)."""

from sar_viz.supervisor.supervisor import UNTRAVERSABLE_HYSTERESIS, Supervisor

__all__ = ["UNTRAVERSABLE_HYSTERESIS", "Supervisor"]
