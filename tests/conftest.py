"""Shared fixtures: models with exact kinematics and noisy trials made from them."""

import gc

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gaitjax  # noqa: F401  (enables float64)
from gaitjax import programs
from gaitjax.testing.models import double_pendulum, humanoid, smooth_motion


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop JAX's compiled programs after each test module, and gaitjax's in-memory ones (the
    next module loads those from the on-disk program cache). Every XLA CPU executable holds
    memory mappings of its own; the whole suite compiles enough of them to reach Linux's
    ``vm.max_map_count`` (65,530), where XLA's next compile aborts the process."""
    yield
    jax.clear_caches()
    programs.clear_memory()
    gc.collect()


@pytest.fixture(scope="session")
def pendulum():
    return double_pendulum()


@pytest.fixture(scope="session")
def body33():
    return humanoid()


def exact_trial(tree, theta, t):
    """Exact slots `(T, P+V, 3)` of `tree` driven by `theta` at times `t`."""
    return jax.vmap(lambda s: tree.pose(theta(s)))(jnp.asarray(t))


def as_data(tree, X, noise=0.0, seed=0, vectors=True):
    """Name → trajectory dict of points (and unit vectors) with Gaussian `noise` (m; rad-ish
    for vectors)."""
    rng = np.random.default_rng(seed)
    X = np.asarray(X) + noise * rng.standard_normal(np.shape(X))
    names = tree.topology.slot_names if vectors else tree.topology.point_names
    return {n: X[:, i] for i, n in enumerate(names)}


@pytest.fixture(scope="session")
def noisy_walk(body33):
    """0.5 s of gait-like motion of the 33-body model at 100 Hz with 5 mm noise."""
    theta = smooth_motion(body33, seed=1)
    t = np.arange(50) / 100.0
    X = exact_trial(body33, theta, t)
    return t, X, as_data(body33, X, noise=0.005, seed=2)


@pytest.fixture(scope="session")
def walk_solution(body33, noisy_walk):
    t, _, data = noisy_walk
    model = gaitjax.calibrate(body33.topology, data, t)
    return model, gaitjax.consistent_kinematics(model, data, t)
