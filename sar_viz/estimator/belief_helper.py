"""The belief map's helper process: `python -m sar_viz.estimator.belief_helper FD`.

Its own module, which nothing imports: run as `__main__`, a module the package already imported
(`belief_process`, through `sar_viz.estimator`) would be executed a second time.
"""

from sar_viz.estimator.belief_process import helper_main
from sar_viz.helper_process import helper_connection

if __name__ == "__main__":
    helper_main(helper_connection())
