"""Shared test set-up: sar_viz first, so its BLAS thread setting applies before numpy loads."""

import sar_viz  # noqa: F401
