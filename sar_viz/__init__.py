"""sar_viz: terrain-aware MPC for heterogeneous biped + quadrotor search and rescue."""
