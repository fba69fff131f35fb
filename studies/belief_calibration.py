"""Belief-score calibration at step 0 (docs: Fidelity): over seeds, how the belief
score S_b = mu + alpha_b sigma ranks the candidate nearest each subject, how S_b correlates with
the belief mean mu, and how the spread of each weighted score term compares.

    python studies/belief_calibration.py [SCENARIO] [SEEDS] [STEPS]

Then, with the scenario's own belief prior, runs each seed STEPS steps (default 200) and reports
how negative the belief GP's mean gets (the average belief is its plain mean over the cell
centres, negative values included, as the paper plots it): the share of cells below 0, the most
negative value, and the average with the mean clipped at 0 beside the plain one.

Compares belief priors (sigma_f, noise): the old 1.0, 0.5, the default 0.3 (targets drawn from
U(0, 1) have std 0.29) and sigma_f fitted by marginal likelihood to the initial samples. The
robots' view only: initial belief samples, candidates, the terrain map's slope lookup; the true
subject positions are used for the rank only (what the study measures, never what scores see).
"""

from __future__ import annotations

import sys

import numpy as np

from sar_viz.planner import auction
from sar_viz.estimator.gp import GaussianProcess
from sar_viz.kinds import profile
from sar_viz.mission import Mission
from sar_viz.scenario import load_scenario

PRIORS: dict[str, tuple[float, float] | None] = {
    "sigma_f 1.0 (before)": (1.0, 0.1), "sigma_f 0.5": (0.5, 0.1),
    "sigma_f 0.3 (default)": (0.3, 0.1), "sigma_f fitted": None}


def spread(a: np.ndarray) -> float:
    return float(np.percentile(a, 95) - np.percentile(a, 5))


def main() -> None:
    scenario = load_scenario(sys.argv[1] if len(sys.argv) > 1 else "paper_default")
    seeds = range(int(sys.argv[2]) if len(sys.argv) > 2 else 20)
    a = scenario.assignment
    rows: dict[str, list[tuple[float, list[int], dict[str, float], float]]] = {k: [] for k in PRIORS}
    for seed in seeds:
        m = Mission(scenario, seed=seed)
        cands = m.candidates()
        xy, y = m.belief_map.initial_xy, m.belief_map.initial_target
        subjects = np.array([s.true_position_m for s in m.initial_record.subjects])
        near = [int(np.argmin(np.linalg.norm(cands - s, axis=1))) for s in subjects]
        robots = m.initial_record.robots
        rxy = np.array([r.position_m[:2] for r in robots])
        kinds = [r.kind for r in robots]
        vmax = np.array([profile(k).v_max_mps(scenario) for k in kinds])
        s_d = auction.time_scores(rxy, cands, vmax)
        disk = auction.unit_disk_samples(np.random.default_rng(0), a.n_ellipse_samples)
        samples = auction.ellipse_samples(rxy, cands, disk, a.ellipse_width_ratio)
        s_t = auction.traversability_scores(samples, m.terrain_map.slope_magnitude_lookup,
                                            a.alpha_t)
        weights = [getattr(a, k) for k in kinds]  # Table I weights per kind
        for name, prior in PRIORS.items():
            sf, noise = prior if prior is not None else (0.5, 0.1)
            gp = GaussianProcess(lengthscale=scenario.belief.lengthscale_m, signal_var=sf**2,
                                 noise_var=noise**2, prior_mean=0.0).fit(xy, y)
            if prior is None:
                gp.fit_hyperparameters()
            mu, var = gp.predict(cands)
            s_b = mu + a.alpha_b * np.sqrt(var)
            ranks = [int((s_b > s_b[j]).sum()) + 1 for j in near]
            b = [i for i, k in enumerate(kinds) if k == "biped"]
            terms = {"w_b S_b": float(np.mean([spread(w.w_b * s_b) for w in weights])),
                     "w_t S_t (bipeds)": float(np.mean([spread(weights[i].w_t * s_t[i])
                                                         for i in b])) if b else 0.0,
                     "w_d S_d": float(np.mean([spread(w.w_d * s_d[i])
                                               for i, w in enumerate(weights)]))}
            rows[name].append((float(np.corrcoef(s_b, mu)[0, 1]), ranks, terms,
                               float(np.sqrt(gp.signal_var))))
    print(f"{scenario.name}, {len(seeds)} seeds, {len(cands)} candidates; rank 1 = best S_b")
    for name, rs in rows.items():
        ranks = [x for r in rs for x in r[1]]
        terms = {k: np.mean([r[2][k] for r in rs]) for k in rs[0][2]}
        print(f"{name:22s} corr(S_b, mu) {np.mean([r[0] for r in rs]):+.2f}  rank of the "
              f"subject's candidate: median {np.median(ranks):.0f} [{min(ranks)}, {max(ranks)}]"
              f"  sigma_f {np.median([r[3] for r in rs]):.2f}  5-95 % spread: "
              + ", ".join(f"{k} {v:.2f}" for k, v in terms.items()))


def negative_means(scenario_name: str, seeds: range, steps: int) -> None:
    scenario = load_scenario(scenario_name)
    c = scenario.belief.cell_m
    xs = (np.arange(int(round(scenario.map.size_m[0] / c))) + 0.5) * c
    ys = (np.arange(int(round(scenario.map.size_m[1] / c))) + 0.5) * c
    share, lowest, plain, clipped = [], [], [], []
    for seed in seeds:
        m = Mission(scenario, seed=seed)
        means = []
        for _ in range(steps):
            m.step()
            means.append(m.belief_map.gp.grid_mean_grad(xs, ys)[0])
        g = np.stack(means)  # (steps, ny, nx)
        share.append(float(np.mean(g < 0.0)))
        lowest.append(float(g.min()))
        plain.append(float(g.mean()))
        clipped.append(float(np.maximum(g, 0.0).mean()))
    print(f"after each of steps 1-{steps}, {len(seeds)} seeds: cells with a negative mean "
          f"{100 * np.mean(share):.1f} % (max over seeds {100 * max(share):.1f} %), most "
          f"negative mean {min(lowest):.3f} (median over seeds {np.median(lowest):.3f}); "
          f"average belief over the steps, plain {np.mean(plain):.4f}, clipped at 0 "
          f"{np.mean(clipped):.4f}")


if __name__ == "__main__":
    main()
    negative_means(sys.argv[1] if len(sys.argv) > 1 else "paper_default",
                   range(int(sys.argv[2]) if len(sys.argv) > 2 else 20),
                   int(sys.argv[3]) if len(sys.argv) > 3 else 200)
