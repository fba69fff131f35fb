"""The interactive viser app (the only package that imports viser).

`serve(...)` runs a server until Ctrl-C (what `sar-viz serve` calls); `ViserApp` is the same
server as an object with `start()` / `stop()`, for tests and notebooks.
"""

from sar_viz.app.server import ViserApp, run_serve, serve
from sar_viz.arguments import add_serve_arguments

__all__ = ["ViserApp", "add_serve_arguments", "run_serve", "serve"]
