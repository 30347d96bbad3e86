"""The weight search as one call: DSE (priors + the few-shot policy) and vanilla composition (the
priors only) are the same search on different members."""

from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np

from ._dse import (Chain, ComposedMmdObjective, ComposedPolicy, Policy, TrajectoryDataset, WeightSearchResult,
                   search_weights)


def compose(members: Sequence[Policy], weights: Any, names: Optional[Sequence[str]] = None) -> ComposedPolicy:
    """A ComposedPolicy of members with weights on the simplex (names default to member<i>)."""
    return ComposedPolicy(list(members), np.asarray(weights, dtype=np.float64), None if names is None else list(names))


def search_composition(members: Sequence[Policy], chain: Chain, demos: TrajectoryDataset,
                       names: Optional[Sequence[str]] = None, objective: Optional[Dict[str, Any]] = None,
                       **search: Any) -> Tuple[ComposedPolicy, WeightSearchResult]:
    """Finds the weights of `members` that minimise MMD-FK to `demos` and returns the composed
    policy with the search's result. This is the paper's in-sample objective: if the last member
    was trained on `demos`, the score favours it (it reproduces them). The cross-fitted search,
    where every demo is scored by a composition whose few-shot member never saw it, is the C++
    pipeline's default (dse/pipeline/few_shot_experiment.hpp, SearchObjective::kHeldOut). `objective` holds ComposedMmdObjective's keyword arguments
    (gamma, rollouts, seed, inference_steps, clip, starts), the other keywords go to search_weights
    (starts, max_iterations, seed, progress, ...).

        dse_policy, found = dse.search_composition(priors + [few_shot], chain, demos)   # DSE
        vanilla, found = dse.search_composition(priors, chain, demos)                    # vanilla
    """
    f = ComposedMmdObjective(list(members), chain, demos, **(objective or {}))
    result = search_weights(f, **search)
    return compose(members, result.weights, names), result
