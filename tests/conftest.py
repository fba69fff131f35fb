"""Shared test set-up: sar_viz first, so its BLAS thread setting applies before numpy loads."""

import pytest  # noqa: E402

import sar_viz  # noqa: F401


@pytest.fixture(scope="session")
def plugin_python(tmp_path_factory: pytest.TempPathFactory):
    """The python of a venv with examples/plugin_policy installed by pip (tests/plugin_env.py)."""
    from plugin_env import install_plugin_venv

    return install_plugin_venv(tmp_path_factory.mktemp("plugin"))
