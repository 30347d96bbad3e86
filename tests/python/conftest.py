"""Fixtures of the Python tests: the FR3, small generated datasets and tiny trained policies
(session-scoped: trained once, in well under a second each). The tests run against the package
in the build tree (PYTHONPATH set by ctest, tests/python/CMakeLists.txt) or an installed one."""

import numpy as np
import pytest

import dse


@pytest.fixture(scope="session")
def chain():
    return dse.Chain.fr3()


@pytest.fixture(scope="session")
def circle(chain):
    return dse.generate_demonstrations(chain, "CircleX", 24, seed=11)


@pytest.fixture(scope="session")
def line(chain):
    return dse.generate_demonstrations(chain, "LineX", 24, seed=12)


@pytest.fixture(scope="session")
def normalizer(circle, line):
    pooled = np.concatenate([circle.trajectories, line.trajectories])
    return dse.Normalizer.fit("minmax", pooled)


@pytest.fixture(scope="session")
def tiny_options():
    return dse.TrainingOptions(steps=120, width=48, depth=2, batch_size=32, seed=5)


@pytest.fixture(scope="session")
def basis(tiny_options, normalizer, circle, line):
    pooled = dse.TrajectoryDataset(np.concatenate([circle.trajectories, line.trajectories]))
    return dse.fit_training_basis(tiny_options, normalizer, pooled)


@pytest.fixture(scope="session")
def schedule():
    return dse.BetaSchedule.cosine(100)


@pytest.fixture(scope="session")
def circle_policy(circle, normalizer, basis, schedule, tiny_options):
    return dse.train_policy(circle, normalizer, basis, schedule, tiny_options)


@pytest.fixture(scope="session")
def line_policy(line, normalizer, basis, schedule, tiny_options):
    return dse.train_policy(line, normalizer, basis, schedule, tiny_options)
