"""Shared test set-up: sar_viz first, so its BLAS thread setting applies before numpy loads.

The tests solve the MPC in CasADi's virtual machine (`SAR_VIZ_MPC_COMPILE=off`, inherited by
the servers and workers they start): compiled solvers give the same records
(tests/test_mpc_compiled.py checks it), and compiling one takes ~25 s of gcc per block shape,
which the many scenario variants of the tests would pay again and again.
"""

import os

os.environ["SAR_VIZ_MPC_COMPILE"] = "off"

import pytest  # noqa: E402

import sar_viz  # noqa: F401


@pytest.fixture(scope="session")
def plugin_python(tmp_path_factory: pytest.TempPathFactory):
    """The python of a venv with examples/plugin_policy installed by pip (tests/plugin_env.py)."""
    from plugin_env import install_plugin_venv

    return install_plugin_venv(tmp_path_factory.mktemp("plugin"))
