"""The baselines a search-and-rescue planner is compared against: the paper's score without its
consensus (`greedy`), its optimal one-to-one assignment (`hungarian`), boustrophedon coverage
(`lawnmower`), frontier-based exploration on the belief (`frontier`), uniform random targets
(`random_search`), and straight-to-target motion through the same plants (`direct`).

Each reads only the `SearchContext` / `MotionRequest` the planner hands it (never the world).
The registry (`sar_viz.planner.policies.registry`) names them; docs/policies.md says what each
does and the choices made where its source is silent.
"""
