"""The "Use from Python" notebook (docs/notebooks/use_from_python.ipynb) runs, cell by cell,
against the current code: a kernel (ipykernel) executes it with nbclient, so it cannot rot."""

from __future__ import annotations

import os
from pathlib import Path

import nbclient
import nbformat

NOTEBOOK = Path(__file__).resolve().parents[1] / "docs" / "notebooks" / "use_from_python.ipynb"


def test_the_use_from_python_notebook_runs_and_shows_the_scene(tmp_path: Path) -> None:
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), (
        "commit the notebook without outputs")
    env_before = os.environ.get("MPLBACKEND")
    os.environ["MPLBACKEND"] = "Agg"  # the kernel inherits it: no display needed
    try:
        client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                         resources={"metadata": {"path": str(tmp_path)}})
        client.execute()  # raises CellExecutionError, with the cell's traceback, on any error
    finally:
        if env_before is None:
            os.environ.pop("MPLBACKEND", None)
        else:
            os.environ["MPLBACKEND"] = env_before
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "tiny" in text and "recorded steps 0 .. 40" in text, text
    html = [o["data"]["text/html"] for o in outputs
            if o.output_type == "display_data" and "text/html" in o.get("data", {})]
    assert any("<iframe srcdoc=" in h for h in html), html  # viser's inline scene
