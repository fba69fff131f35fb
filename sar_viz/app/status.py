"""What the Status panel shows besides the step record, and when it and the plots refresh.

The tick thread notes every step (`on_record`) and every notable command (`note`); the panel and
the live plots are redrawn at most `STATUS_HZ` / `PLOT_HZ` times a second, and only when
something changed, so a paused server sends an idle browser nothing. The live server and the
replay (which rebuilds the board for the step it jumps to) share it. `StepPace` measures the
steps per second actually achieved while playing: a mission whose step takes longer than the
chosen period falls behind, and the panel says so.
"""

from __future__ import annotations

from collections import deque

from sar_viz.record import StepRecord

STATUS_HZ = 4.0
"""Upper bound on Status-panel refreshes per second."""
PLOT_HZ = 2.0
"""Upper bound on live-plot refreshes per second."""
RECENT_EVENTS = 6
"""Lines of the Status panel's event list."""
EVENTS_PER_STEP = 3
"""A step's newest events that enter the list (a busy step does not push out the others)."""
PACE_STEPS = 10
"""The achieved rate is measured over the last this many played steps (a few seconds at the
usual speeds: it follows a mission that slows down as its maps grow)."""


class StepPace:
    """Steps per second the tick thread achieves while playing.

    The start times of consecutive played steps; a Step click or a pause breaks the run (the
    interval across a pause is not a step's), so the rate is that of the current run only.
    """

    def __init__(self) -> None:
        self.starts: deque[float] = deque(maxlen=PACE_STEPS + 1)
        """`time.monotonic()` at the start of each played step of the current run."""

    def stepped(self, now_s: float, playing: bool) -> None:
        """A step started at `now_s`; `playing`: as part of Play (not a single Step)."""
        if playing:
            self.starts.append(now_s)
        else:
            self.starts.clear()

    def stopped(self) -> None:
        """Paused (or a new mission): the next played step starts a new run."""
        self.starts.clear()

    def rate(self) -> float | None:
        """Achieved steps per second over the run's last `PACE_STEPS` steps (None: fewer than
        two played steps yet)."""
        if len(self.starts) < 2:
            return None
        span = self.starts[-1] - self.starts[0]
        return (len(self.starts) - 1) / span if span > 0.0 else None


class StatusBoard:
    """Solver fallbacks so far, the recent events, and whether the panel and plots are due."""

    def __init__(self) -> None:
        self.fallbacks = 0
        """Steps whose MPC plan was a fallback, since the mission's start."""
        self.last_fallback_step: int | None = None
        self.events: deque[str] = deque(maxlen=RECENT_EVENTS)
        """The newest event lines, oldest first."""
        self.status_dirty = True
        self.plots_dirty = True
        self._last_status_s = -1e9
        self._last_plot_s = -1e9
        self.pace = StepPace()
        """The steps per second achieved while playing."""

    def clear(self) -> None:
        """A new mission: nothing happened yet."""
        self.fallbacks, self.last_fallback_step = 0, None
        self.events.clear()
        self.pace.stopped()
        self.status_dirty = True

    def achieved_rate(self, playing: bool) -> float | None:
        """Steps per second achieved while playing (None when paused: a pause ends the run)."""
        if not playing:
            self.pace.stopped()
            return None
        return self.pace.rate()

    def note(self, line: str) -> None:
        self.events.append(line)
        self.status_dirty = True

    def on_record(self, record: StepRecord) -> None:
        """A step was taken (or shown): count its fallback, keep its newest events."""
        if record.mpc_status != "ok":
            self.fallbacks += 1
            self.last_fallback_step = record.step
        for event in record.events[-EVENTS_PER_STEP:]:
            self.events.append(f"step {event.step}: {event.message}")
        self.status_dirty = self.plots_dirty = True

    def status_due(self, now_s: float) -> bool:
        """True (and the board marked clean) when the panel should be redrawn now."""
        if not self.status_dirty or now_s - self._last_status_s < 1.0 / STATUS_HZ:
            return False
        self._last_status_s, self.status_dirty = now_s, False
        return True

    def plots_due(self, now_s: float) -> bool:
        """True (and the plots marked drawn) when a step added to the history and the plots
        were last drawn long enough ago."""
        if not self.plots_dirty or now_s - self._last_plot_s < 1.0 / PLOT_HZ:
            return False
        self.plots_drawn(now_s)
        return True

    def plots_drawn(self, now_s: float) -> None:
        """The plots were redrawn (by `plots_due` or directly, e.g. after a replay's jump)."""
        self._last_plot_s, self.plots_dirty = now_s, False
