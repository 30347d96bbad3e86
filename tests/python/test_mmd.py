"""MMD-FK from Python against a NumPy re-implementation of paper Eq. 5-6 on small inputs, its
gradient against finite differences, the median heuristic and the permutation test."""

import numpy as np
import pytest

import dse


def kernel_matrix(fa, fb, weights, gamma, kind="rational_quadratic"):
    """K_FK between feature sets (count, M, H, 3): sum_m w_m k(mean_k |P_mk - P'_mk|^2)."""
    H = fa.shape[2]
    d2 = ((fa[:, None] - fb[None, :]) ** 2).sum(axis=(-1, -2)) / H   # (a, b, M)
    k = (1 + gamma / 2 * d2) ** -2 if kind == "rational_quadratic" else np.exp(-gamma / 2 * d2)
    return k @ (weights / weights.sum())


def numpy_mmd(chain, x, y, gamma, statistic="u", kind="rational_quadratic"):
    fx, fy = chain.fk_features(x), chain.fk_features(y)
    w = chain.control_point_weights
    kxx, kyy, kxy = (kernel_matrix(a, b, w, gamma, kind) for a, b in ((fx, fx), (fy, fy), (fx, fy)))
    m, n = len(x), len(y)
    if statistic == "u":
        return ((kxx.sum() - np.trace(kxx)) / (m * (m - 1)) + (kyy.sum() - np.trace(kyy)) / (n * (n - 1))
                - 2 * kxy.mean())
    return kxx.mean() + kyy.mean() - 2 * kxy.mean()


@pytest.fixture(scope="module")
def sets(circle, line):
    return circle.trajectories[:7], line.trajectories[:5]


@pytest.mark.parametrize("statistic", ["u", "v"])
@pytest.mark.parametrize("kind", ["rational_quadratic", "gaussian"])
def test_mmd_fk_equals_numpy(chain, sets, statistic, kind):
    x, y = sets
    value = dse.mmd_fk(chain, x, y, 150.0, statistic=statistic, kernel=kind)
    expected = numpy_mmd(chain, x, y, 150.0, statistic, kind)
    assert value == pytest.approx(expected, rel=1e-10, abs=1e-13)
    assert abs(value) > 1e-3  # two different skills: far from zero


def test_u_statistic_is_unbiased_for_equal_distributions_and_v_is_not(chain, circle):
    x, y = circle.trajectories[:12], circle.trajectories[12:]
    u = dse.mmd_fk(chain, x, y, 100.0)
    v = dse.mmd_fk(chain, x, y, 100.0, statistic="v")
    assert v > u and v > 0


def test_objective_value_and_gradient(chain, sets):
    x, y = sets
    f = dse.MmdFk(chain, y, 150.0)
    assert f.num_demos == 5 and f.horizon == y.shape[1]
    assert f.value(x) == pytest.approx(dse.mmd_fk(chain, x, y, 150.0), rel=1e-10)
    value, grad = f.value_and_gradient(x)
    assert value == pytest.approx(f.value(x), rel=1e-12)
    assert grad.shape == x.shape
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(6):  # random coordinates by central differences
        i, k, j = rng.integers(len(x)), rng.integers(x.shape[1]), rng.integers(7)
        up, down = x.copy(), x.copy()
        up[i, k, j] += h
        down[i, k, j] -= h
        numeric = (f.value(up) - f.value(down)) / (2 * h)
        assert grad[i, k, j] == pytest.approx(numeric, rel=1e-4, abs=1e-9)
    direction = rng.standard_normal(x.shape)
    numeric = (f.value(x + h * direction) - f.value(x - h * direction)) / (2 * h)
    assert (grad * direction).sum() == pytest.approx(numeric, rel=1e-5)


def test_median_heuristic_equals_numpy(chain, sets):
    x, y = sets
    pooled = chain.fk_features(np.concatenate([x, y]))
    H = pooled.shape[2]
    i, j = np.triu_indices(len(pooled), 1)
    d2 = ((pooled[i] - pooled[j]) ** 2).sum(axis=(-1, -2)) / H          # (pairs, M), all weights > 0
    expected = np.median(d2.ravel())
    assert dse.median_squared_distance(chain, x, y) == pytest.approx(expected, rel=1e-12)
    assert dse.median_heuristic_gamma(chain, x, y) == pytest.approx(2 / expected, rel=1e-12)
    single = chain.fk_features(x)
    i, j = np.triu_indices(len(x), 1)
    expected_x = np.median((((single[i] - single[j]) ** 2).sum(axis=(-1, -2)) / H).ravel())
    assert dse.median_squared_distance(chain, x) == pytest.approx(expected_x, rel=1e-12)


def test_permutation_test(chain, circle, line):
    x, y = circle.trajectories[:10], line.trajectories[:10]
    different = dse.permutation_test(chain, x, y, 100.0, permutations=199, seed=4)
    assert different.statistic == pytest.approx(dse.mmd_fk(chain, x, y, 100.0), rel=1e-10)
    assert different.num_permutations == 199
    assert different.p_value == pytest.approx((1 + different.num_at_least) / 200)
    assert different.p_value < 0.01   # two different skills
    same = dse.permutation_test(chain, circle.trajectories[:10], circle.trajectories[10:20], 100.0,
                                permutations=199, seed=4)
    assert same.p_value > 0.05
    again = dse.permutation_test(chain, x, y, 100.0, permutations=199, seed=4)
    assert (again.num_at_least, again.statistic) == (different.num_at_least, different.statistic)
