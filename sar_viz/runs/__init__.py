"""Runs on disk: headless runs (`runner`), run directories (`report`), the state log a replay
reads (`statelog`, `replay`) and a steered run's commands (`steering`)."""
