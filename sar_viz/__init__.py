"""sar_viz: terrain-aware MPC for heterogeneous biped + quadrotor search and rescue."""

import os

# The tick's linear algebra is many small matrices (n <= ~1600): on the 2-core target machine a
# multi-threaded BLAS spends more time handing work between threads than computing, and slows
# ~10x when another process holds a core. One thread unless the user asked otherwise; this only
# takes effect when sar_viz is imported before numpy (the CLI, the server, the tests' conftest).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from sar_viz import _moved  # noqa: E402 - after the BLAS setting, which must come first

_moved.install()
