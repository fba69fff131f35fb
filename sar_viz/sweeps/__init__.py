"""Many runs: parameter sweeps (`sweep`), the paper's comparisons (`experiment`) and the Dask
backend that runs them on a cluster (`dask_backend`)."""
