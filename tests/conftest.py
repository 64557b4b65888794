"""Shared fixtures: models with exact kinematics and noisy trials made from them."""

import gc
import os
import shutil
import tempfile
from pathlib import Path

# The suite's programs compile with LLVM's optimizations off, as do the processes it starts (they
# inherit the variable): the cold suite is mostly compiling, and took 13 min 38 s so against
# 16 min 53 s optimized (2026-12-25, a 2-core AMD EPYC, two runs half an hour apart; the tests
# that compile most are 1.3–2× faster so, those that run most, the Monte Carlo bands and the
# walking fits, two to four times slower; the fast tier after an edit, back to back: 3 min 07 s
# so, 2 min 30 s and 2 min 55 s optimized).
# The answers do not depend on it: the walking example's tables agree to their last printed
# digit, and a test compares the core stages compiled both ways (test_programs.py). Flags CI
# sets itself are kept.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

import jax  # noqa: E402  (after XLA_FLAGS)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import gaitjax  # noqa: E402, F401  (enables float64)
from gaitjax import programs  # noqa: E402
from gaitjax.testing.models import double_pendulum, humanoid, smooth_motion  # noqa: E402


def pytest_configure(config):
    """The suite's own program cache, ``cache_dir()/test-suite``, bounded at 2 GB: its programs,
    compiled as above, never serve a user's run, and at LLVM's O0 they are large (356 MB after
    one cold run, 469 MB after a few more, 2026-12-25), so in the user's cache (500 MB by
    default) they would push out the user's programs and each other, and a later run would
    compile the evicted ones again (the fast tier after an edit to gaitjax/io took 4 min 24 s
    in such a cache). ``GAITJAX_CACHE_DIR`` and ``GAITJAX_CACHE_MAX_MB`` given by the caller
    are kept.

    One JAX compilation cache for the session and the processes it starts (notebook kernels,
    the command line, Dask workers, pytest-xdist's workers), kept beside gaitjax's programs (in
    ``cache_dir()/xla``, so that the next run of the suite starts warm; a temporary one when the
    program cache is off): a program compiled once — the fitting objectives' gradients, say,
    which notebook 03 shows again — is loaded, not compiled, everywhere else. Entries are keyed
    by the program and the JAX version, so a stale one is never found. Every compile is kept,
    not only those over JAX's default second: the tests' many small programs (their fixtures'
    jitted motions, the finite-difference residuals) cost the fast tier 3 min 18 s after an
    edit to gaitjax/io compiled again, 2 min 32 s loaded (2026-12-23, a 2-core AMD EPYC)."""
    if "GAITJAX_CACHE_DIR" not in os.environ and programs.cache_dir() is not None:
        os.environ["GAITJAX_CACHE_DIR"] = str(programs.cache_dir() / "test-suite")
    os.environ.setdefault("GAITJAX_CACHE_MAX_MB", "2000")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    jax.config.update(
        "jax_persistent_cache_min_compile_time_secs", float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"])
    )
    if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
        root = programs.cache_dir()
        if root is None:
            root = Path(tempfile.mkdtemp(prefix="gaitjax-tests-"))
            config.add_cleanup(lambda: shutil.rmtree(root, ignore_errors=True))
        os.environ["JAX_COMPILATION_CACHE_DIR"] = str(root / "xla")
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])


def _mappings() -> int:
    """Memory mappings of this process (Linux; 0 elsewhere)."""
    try:
        with open("/proc/self/maps", "rb") as fh:
            return sum(1 for _ in fh)
    except OSError:
        return 0


def _map_limit() -> int:
    try:
        with open("/proc/sys/vm/max_map_count") as fh:
            return int(fh.read())
    except (OSError, ValueError):
        return 65530


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop JAX's compiled programs and gaitjax's in-memory ones once this process holds half
    the memory mappings Linux allows (``vm.max_map_count``): every XLA CPU executable holds
    mappings of its own, and at the limit XLA's next compile aborts the process. Later tests
    load what they need again from the on-disk caches."""
    yield
    if _mappings() > _map_limit() // 2:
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
    return jax.jit(jax.vmap(lambda s: tree.pose(theta(s))))(jnp.asarray(t))  # one program, no op-by-op compiles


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
