"""The weight search from Python: the objective against MMD-FK of its own samples, its exact
gradient against central differences, the search's result, its progress callback, DSE and vanilla."""

import numpy as np
import pytest

import dse


@pytest.fixture(scope="module")
def objective(circle_policy, line_policy, chain, circle):
    demos = circle.select(list(range(6)))
    return dse.ComposedMmdObjective([circle_policy, line_policy], chain, demos, rollouts=12, seed=3)


def test_value_is_mmd_fk_of_the_composed_samples(objective, chain, circle, circle_policy, line_policy):
    demos = circle.trajectories[:6]
    w = np.array([0.4, 0.6])
    value = objective.value(w)
    samples = objective.last_samples
    assert samples.shape == (12, 32, 7)
    assert value == pytest.approx(dse.mmd_fk(chain, samples, demos, objective.gamma), rel=1e-9)
    assert objective.gamma == pytest.approx(dse.median_heuristic_gamma(chain, demos), rel=1e-12)
    # The samples are the composed policy's, from the demos' starts (cycled) and the same plan; the
    # sampler and the objective sum the members' noise in the same order.
    starts = np.array([demos[i % 6, 0] for i in range(12)])
    composed = dse.compose([circle_policy, line_policy], w).sample(starts, seed=3)
    np.testing.assert_allclose(samples, composed, atol=1e-4)


def test_exact_gradient_matches_central_differences(circle_policy, line_policy, chain, circle):
    # Without x0-clipping f is smooth in w (with it, piecewise smooth: differences straddle kinks).
    smooth = dse.ComposedMmdObjective([circle_policy, line_policy], chain, circle.select(list(range(6))),
                                      rollouts=12, seed=3, clip=0.0)
    w = np.array([0.35, 0.65])
    value, grad = smooth.value_and_gradient(w)
    assert smooth.has_exact_gradient and grad.shape == (2,)
    _, numeric = smooth.central_difference_gradient(w, 1e-3)
    assert value == pytest.approx(smooth.value(w), rel=1e-12)
    # float32 sampling: f carries ~1e-7 of rounding, ~5e-5 in a difference quotient of step 1e-3.
    np.testing.assert_allclose(grad, numeric, rtol=1e-2, atol=1e-2 * np.abs(numeric).max())


def test_search_finds_a_better_point_on_the_simplex(objective):
    reports = []
    before = objective.num_evaluations
    result = dse.search_weights(objective, starts=2, max_iterations=8, seed=1, progress=reports.append)
    assert result.weights.shape == (2,) and (result.weights >= 0).all()
    assert result.weights.sum() == pytest.approx(1, abs=1e-12)
    assert result.cost <= min(s.initial_cost for s in result.starts) + 1e-12
    assert result.cost == pytest.approx(objective.value(result.weights), rel=1e-9)
    assert result.evaluations == objective.num_evaluations - before - 1 > 0  # the check above is one more
    assert result.exact_gradient and len(result.starts) == 2 and reports
    assert {r.start for r in reports} == {0, 1}
    again = dse.search_weights(objective, starts=2, max_iterations=8, seed=1)
    assert again.weights.tobytes() == result.weights.tobytes()


def test_starts_are_those_of_the_search(objective):
    starts = dse.weight_search_starts(objective, starts=3, seed=2)
    result = dse.search_weights(objective, starts=3, seed=2, max_iterations=2)
    for start, used in zip(starts, result.starts):
        np.testing.assert_array_equal(start, used.initial)


def test_progress_exception_reaches_the_caller(objective):
    def fail(report):
        raise RuntimeError("from the callback")
    with pytest.raises(RuntimeError, match="from the callback"):
        dse.search_weights(objective, starts=1, max_iterations=3, progress=fail)


def test_dse_and_vanilla(circle_policy, line_policy, chain, circle):
    demos = circle.select(list(range(6)))
    vanilla, found = dse.search_composition([line_policy, line_policy], chain, demos, names=["a", "b"],
                                            objective={"rollouts": 8}, starts=1, max_iterations=4)
    assert vanilla.names == ["a", "b"] and found.weights.shape == (2,)
    dse_policy, found_dse = dse.search_composition([line_policy, circle_policy], chain, demos,
                                                   objective={"rollouts": 8}, starts=2, max_iterations=6)
    # The circle member is trained on the demos' skill: DSE weights it more, and fits better.
    assert found_dse.weights[1] > found_dse.weights[0]
    assert found_dse.cost < found.cost
    assert dse_policy.weights.tolist() == found_dse.weights.tolist()
