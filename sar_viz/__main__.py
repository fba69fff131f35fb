"""`python -m sar_viz` is the `sar-viz` command."""

from sar_viz.cli import main

raise SystemExit(main())
