"""A fresh venv with examples/plugin_policy pip-installed, as a third party installs a plugin.

The venv borrows this venv's third-party packages and the checkout's sar_viz by path (a .pth
file), so nothing is downloaded; the plugin itself is built and installed by pip from its own
pyproject.toml, and sar_viz finds it only through its entry point.
"""

from __future__ import annotations

import subprocess
import sys
import sysconfig
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "examples" / "plugin_policy"
PLUGIN_POLICY = "expanding_square"


def install_plugin_venv(base: Path) -> Path:
    """The python of a new venv under `base` holding the installed plugin."""
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=120)
    python = venv / "bin" / "python"
    purelib = "import sysconfig; print(sysconfig.get_path('purelib'))"
    site = Path(subprocess.run([str(python), "-c", purelib], check=True, capture_output=True,
                               text=True).stdout.strip())
    (site / "borrowed.pth").write_text(f"{ROOT}\n{sysconfig.get_path('purelib')}\n")
    build = base / "build"  # pip builds in a copy: the checkout's example stays clean
    subprocess.run(["cp", "-r", str(PLUGIN), str(build)], check=True)
    done = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                           "--no-deps", "--no-index", "--no-build-isolation", "-q", str(build)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return python
