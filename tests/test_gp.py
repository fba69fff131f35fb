"""GaussianProcess against scikit-learn, finite differences and batch fits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_triangular
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF
from sklearn.gaussian_process.kernels import ConstantKernel as C

from sar_viz.estimator.gp import GaussianProcess, _chol_rank_update

ELL, S2, NOISE = 1.75, 0.45**2, 0.02**2


def _data(rng: np.random.Generator, n: int):
    X = rng.uniform(0.0, 20.0, (n, 2))
    y = 0.5 * np.sin(X[:, 0] / 2.5) + 0.3 * np.cos(X[:, 1] / 3.0) + 0.02 * rng.normal(size=n)
    return X, y


def _sklearn(X, y, ell=ELL, s2=S2, noise=NOISE):
    kernel = C(s2, "fixed") * RBF(ell, "fixed")
    return GaussianProcessRegressor(kernel, alpha=noise, optimizer=None, normalize_y=False).fit(
        X, y
    )


def _assert_same_posterior(a: GaussianProcess, b: GaussianProcess, pts, tol=1e-9):
    ma, va = a.predict(pts)
    mb, vb = b.predict(pts)
    np.testing.assert_allclose(ma, mb, atol=tol, rtol=0)
    np.testing.assert_allclose(va, vb, atol=tol, rtol=0)
    np.testing.assert_allclose(a.grad_mean(pts), b.grad_mean(pts), atol=tol, rtol=0)


@pytest.mark.parametrize("prior", [0.0, 0.7, "data"])
def test_mean_and_variance_match_sklearn(prior):
    rng = np.random.default_rng(1)
    X, y = _data(rng, 150)
    gp = GaussianProcess(ELL, S2, NOISE, prior_mean=prior).fit(X, y)
    m = y.mean() if prior == "data" else float(prior)
    ref = _sklearn(X, y - m)
    Xs = rng.uniform(-2.0, 22.0, (200, 2))
    mu_ref, std_ref = ref.predict(Xs, return_std=True)
    mu, var = gp.predict(Xs)
    np.testing.assert_allclose(mu, mu_ref + m, atol=1e-6, rtol=0)
    np.testing.assert_allclose(var, std_ref**2, atol=1e-6, rtol=0)
    np.testing.assert_allclose(gp.predict_mean(Xs), mu_ref + m, atol=1e-6, rtol=0)


def test_grad_mean_matches_central_differences():
    rng = np.random.default_rng(2)
    X, y = _data(rng, 80)
    gp = GaussianProcess(ELL, S2, NOISE, prior_mean="data").fit(X, y)
    P = rng.uniform(0.0, 20.0, (40, 2))
    h = 1e-5
    fd = np.empty_like(P)
    for d in range(2):
        e = np.zeros(2)
        e[d] = h
        fd[:, d] = (gp.predict(P + e)[0] - gp.predict(P - e)[0]) / (2 * h)
    np.testing.assert_allclose(gp.grad_mean(P), fd, atol=1e-7, rtol=1e-6)


@pytest.mark.parametrize("prior", [0.0, "data"])
def test_incremental_add_equals_batch_fit(prior):
    rng = np.random.default_rng(3)
    X, y = _data(rng, 130)
    inc = GaussianProcess(ELL, S2, NOISE, prior_mean=prior)
    inc.add(X[:10], y[:10])  # add on an empty GP
    for a in range(10, 130, 20):
        inc.add(X[a : a + 20], y[a : a + 20])
    batch = GaussianProcess(ELL, S2, NOISE, prior_mean=prior).fit(X, y)
    assert inc.n == batch.n == 130
    _assert_same_posterior(inc, batch, rng.uniform(0.0, 20.0, (60, 2)))


def test_remove_equals_batch_fit_of_kept_points():
    rng = np.random.default_rng(4)
    X, y = _data(rng, 200)
    gp = GaussianProcess(ELL, S2, NOISE, prior_mean="data").fit(X, y)
    drop = [0, 1, 57, 58, 120, 199]
    gp.remove(drop)
    keep = np.setdiff1d(np.arange(200), drop)
    np.testing.assert_array_equal(gp.X, X[keep])  # kept points keep their order
    batch = GaussianProcess(ELL, S2, NOISE, prior_mean="data").fit(X[keep], y[keep])
    _assert_same_posterior(gp, batch, rng.uniform(0.0, 20.0, (60, 2)))
    gp.remove(np.arange(gp.n))
    assert gp.n == 0
    mean, var = gp.predict([[3.0, 4.0]])
    assert mean[0] == 0.0 and var[0] == pytest.approx(S2)


def test_factor_grown_in_place_through_adds_and_removes_equals_a_fresh_factorization():
    """The factor lies in a buffer with room to grow: additions write their rows in place
    (the buffer is replaced only when full), removals compact into the spare buffer. Through
    40 adds and 6 removals the factor stays the lower Cholesky factor of K + noise I (numpy's
    own factorization), zero above the diagonal, its solves are scipy's on a contiguous copy
    to the bit, and the posterior is a batch fit's."""
    rng = np.random.default_rng(11)
    gp = GaussianProcess(ELL, S2, NOISE, prior_mean="data")
    X, y = _data(rng, 12)
    gp.add(X, y)  # a fit: the factor is `cholesky`'s, Fortran-ordered, solved as scipy does
    r = rng.normal(size=(gp.n, 3))
    assert gp._L.flags.f_contiguous
    assert np.array_equal(gp._solve(r), solve_triangular(gp._L, r, lower=True))
    assert np.array_equal(gp._solve(r, trans=True), solve_triangular(gp._L, r, lower=True,
                                                                     trans="T"))
    buffers = []
    for i in range(40):
        Xn, yn = _data(rng, int(rng.integers(1, 9)))
        gp.add(Xn, yn)
        buffers.append(id(gp._factor._buf))
        if i % 7 == 6:
            gp.remove(rng.choice(gp.n, size=4, replace=False))
    changes = sum(a != b for a, b in zip(buffers, buffers[1:], strict=False))
    assert changes <= 12  # 6 removals and a few growths past the room, not one per addition
    assert gp._factor._buf.shape[0] > gp.n  # room left: L is a view into a larger buffer
    L = np.ascontiguousarray(gp._L)
    K = gp.kernel(gp.X, gp.X) + NOISE * np.eye(gp.n)
    np.testing.assert_allclose(L, np.linalg.cholesky(K), atol=1e-9, rtol=0)
    assert not np.triu(L, 1).any()
    rhs = rng.normal(size=(gp.n, 5))
    assert np.array_equal(gp._solve(rhs), solve_triangular(L, rhs, lower=True))
    assert np.array_equal(gp._solve(rhs[:, 0], trans=True),
                          solve_triangular(L, rhs[:, 0], lower=True, trans="T"))
    batch = GaussianProcess(ELL, S2, NOISE, prior_mean="data").fit(gp.X, gp.y)
    _assert_same_posterior(gp, batch, rng.uniform(0.0, 20.0, (60, 2)))


def test_blocked_cholesky_rank_update_matches_numpy():
    rng = np.random.default_rng(5)
    m, r = 150, 7  # more than two panels
    A = rng.normal(size=(m, m))
    K = A @ A.T / m + np.eye(m)
    V = rng.normal(size=(m, r))
    L = np.linalg.cholesky(K)
    _chol_rank_update(L, V)
    np.testing.assert_allclose(L, np.linalg.cholesky(K + V @ V.T), atol=1e-10)
    assert np.all(np.diag(L) > 0) and np.allclose(np.triu(L, 1), 0.0)


def test_grid_products_equal_pointwise_prediction_through_updates():
    rng = np.random.default_rng(6)
    X, y = _data(rng, 400)
    gp = GaussianProcess(ELL, S2, NOISE, prior_mean="data").fit(X[:150], y[:150])
    xs = np.linspace(0.0, 20.0, 23)
    ys = np.linspace(-1.0, 21.0, 17)

    def check():
        mean, std, gx, gy = gp.grid_products(xs, ys)
        assert mean.shape == std.shape == gx.shape == gy.shape == (ys.size, xs.size)
        P = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)  # row = y, column = x
        m, v = gp.predict(P)
        g = gp.grad_mean(P)
        np.testing.assert_allclose(mean.ravel(), m, atol=1e-9, rtol=0)
        np.testing.assert_allclose(std.ravel() ** 2, v, atol=1e-9, rtol=0)
        np.testing.assert_allclose(gx.ravel(), g[:, 0], atol=1e-9, rtol=0)
        np.testing.assert_allclose(gy.ravel(), g[:, 1], atol=1e-9, rtol=0)

    check()  # computed from scratch, then tracked incrementally below
    nxt = 150
    for step in range(12):
        gp.add(X[nxt : nxt + 20], y[nxt : nxt + 20])
        nxt += 20
        gp.remove(rng.choice(gp.n, size=5 + step, replace=False))
        if step % 4 == 3:
            check()
    check()


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="noise_var"):
        GaussianProcess(ELL, S2, 0.0)
    with pytest.raises(ValueError, match="prior_mean"):
        GaussianProcess(ELL, S2, NOISE, prior_mean="median")
    gp = GaussianProcess(ELL, S2, NOISE)
    with pytest.raises(ValueError, match=r"shape \(n, 2\)"):
        gp.fit(np.zeros((5, 3)), np.zeros(5))
    with pytest.raises(ValueError, match="y must have shape"):
        gp.fit(np.zeros((5, 2)), np.zeros(4))
    with pytest.raises(ValueError, match="NaN"):
        gp.fit([[0.0, np.nan]], [1.0])
    gp.fit([[0.0, 0.0]], [1.0])
    with pytest.raises(ValueError, match="NaN"):
        gp.add([[1.0, 1.0]], [np.inf])
    with pytest.raises(ValueError, match="indices"):
        gp.remove([3])


def test_log_marginal_likelihood_matches_sklearn():
    rng = np.random.default_rng(7)
    X, y = _data(rng, 60)
    gp = GaussianProcess(ELL, S2, NOISE, prior_mean="data").fit(X, y)
    kernel = C(S2) * RBF(ELL)  # free hyperparameters so theta can be passed; no optimizer
    ref = GaussianProcessRegressor(kernel, alpha=NOISE, optimizer=None).fit(X, y - y.mean())
    for ell, s2 in [(ELL, S2), (1.0, 0.5), (3.0, 0.05)]:
        want = ref.log_marginal_likelihood(np.log([s2, ell]))
        assert gp.log_marginal_likelihood(ell, s2) == pytest.approx(want, rel=1e-9)


def test_fit_hyperparameters_finds_sklearn_optimum():
    rng = np.random.default_rng(8)
    X, y = _data(rng, 60)
    r = y - y.mean()
    kernel = C(S2, (1e-4, 1e3)) * RBF(ELL, (0.05, 50.0))
    ref = GaussianProcessRegressor(kernel, alpha=NOISE, normalize_y=False).fit(X, r)
    gp = GaussianProcess(ELL, S2, NOISE, prior_mean="data").fit(X, y)
    lml = gp.fit_hyperparameters()
    assert lml == pytest.approx(ref.log_marginal_likelihood_value_, abs=1e-4)
    assert lml >= ref.log_marginal_likelihood_value_ - 1e-6
    assert gp.lengthscale == pytest.approx(ref.kernel_.k2.length_scale, rel=1e-3)
    assert gp.signal_var == pytest.approx(ref.kernel_.k1.constant_value, rel=1e-3)
    # the GP was refactorized with the optimum
    ref_mean = ref.predict(X[:5]) + y.mean()
    np.testing.assert_allclose(gp.predict(X[:5])[0], ref_mean, atol=1e-4)


def test_grid_average_mean_and_grid_std_equal_pointwise_predictions():
    """The closed-form grid average (separable kernel) and the tracked std alone agree with
    the mean / std predicted point by point, through adds and removes."""
    rng = np.random.default_rng(12)
    gp = GaussianProcess(1.75, 0.3**2, 0.1**2, prior_mean=0.0)
    gp.fit(rng.uniform(0, 20, (60, 2)), rng.uniform(0, 1, 60))
    xs = (np.arange(40) + 0.5) * 0.5
    ys = (np.arange(30) + 0.5) * 0.5
    P = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    for step in range(3):
        mean, var = gp.predict(P)
        assert gp.grid_average_mean(xs, ys) == pytest.approx(float(mean.mean()), abs=1e-12)
        np.testing.assert_allclose(gp.grid_std(xs, ys).ravel(), np.sqrt(var), atol=1e-9)
        gp.add(rng.uniform(0, 20, (7, 2)), rng.uniform(0, 1, 7))
        if step == 1:
            gp.remove([0, 5, 9])
    empty = GaussianProcess(1.75, 1.0, 0.01, prior_mean=0.2)
    assert empty.grid_average_mean(xs, ys) == 0.2


def test_grid_average_mean_kept_per_point_equals_a_fresh_sum_to_the_bit():
    """The per-point axis means kept across adds, removes, a refit, another grid and another
    lengthscale give what the formula gives on the data from scratch, to the bit."""
    rng = np.random.default_rng(5)
    gp = GaussianProcess(1.75, 0.3**2, 0.1**2, prior_mean="data")
    gp.fit(rng.uniform(0, 20, (80, 2)), rng.uniform(0, 1, 80))
    xs = (np.arange(40) + 0.5) * 0.5
    ys = (np.arange(40) + 0.5) * 0.5

    def fresh(xs, ys):
        X = gp.X
        ex = np.exp((xs[None, :] - X[:, :1]) ** 2 * (-0.5 / gp.lengthscale**2)).mean(axis=1)
        ey = np.exp((ys[None, :] - X[:, 1:]) ** 2 * (-0.5 / gp.lengthscale**2)).mean(axis=1)
        return float(gp.mean_value + np.sum(gp.signal_var * gp.alpha * ex * ey))

    for step in range(12):
        assert gp.grid_average_mean(xs, ys) == fresh(xs, ys), step
        if step % 3 == 0:
            gp.add(rng.uniform(0, 20, (5, 2)), rng.uniform(0, 1, 5))
        elif step % 3 == 1:
            gp.remove(rng.choice(gp.n, 4, replace=False))
        else:
            gp.add(rng.uniform(0, 20, (1, 2)), rng.uniform(0, 1, 1))
            gp.remove([gp.n - 1, 0])
    other = xs[::2] + 0.1
    assert gp.grid_average_mean(other, ys) == fresh(other, ys)
    assert gp.grid_average_mean(xs, ys) == fresh(xs, ys)
    gp.fit(rng.uniform(0, 20, (30, 2)), rng.uniform(0, 1, 30))
    assert gp.grid_average_mean(xs, ys) == fresh(xs, ys)
    gp.lengthscale = 2.5  # what fit_hyperparameters does before it refactorizes
    gp.fit(gp.X, gp.y)
    assert gp.grid_average_mean(xs, ys) == fresh(xs, ys)
