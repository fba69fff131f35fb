"""Many runs: parameter sweeps (`sweep`: `spec`, `cells`, `engine`, `measure`, `table`,
`effects`, `plots`), the paper's comparisons (`experiment`), their statistics (`stats`) and the
Dask backend that runs them on a cluster (`dask_backend`). Imports point one way: the
experiment uses the sweep engine, never the reverse."""
