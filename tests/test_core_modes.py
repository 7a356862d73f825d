"""The two formulations of the core iteration against each other and the reference.

``mode="datapass"`` evaluates the fourth-order statistics of every iteration by two passes over
the samples; ``mode="moments"`` accumulates the moment tensor in one pass and contracts it
(docs/algorithm.md, "The moment-tensor form"); ``mode="auto"`` picks the tensor for real data
with up to 24 channels. All must follow the same iterates up to rounding. As in
test_core_vs_reference.py, sources whose reference result is ill-conditioned (moves under a
1e-13 perturbation, e.g. steps along a rounding-noise gradient) are excluded, with every source
deflated after them.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given, note, settings
from hypothesis import strategies as st
from strategies import LAYOUTS, make_mixture, mixtures, robustica_options, with_layout
from test_core_vs_reference import (
    fixed_by_deflation,
    noise_driven_prefix,
    report,
    rounding_level_gradients,
    run_quietly,
    source_errors,
    well_conditioned_prefix,
)

from effprof import _core, ica, reference
from effprof._validation import MODES

FIXED_TOLERANCE = 1e-9


def compare_modes(x: np.ndarray, options: dict, tolerance: float, iteration_slack: int) -> int:
    """Datapass, moments and auto agree (with each other and the reference) on the
    well-conditioned sources; returns how many sources were compared."""
    try:
        expected = run_quietly(reference.robustica, x, **options)
    except ValueError:
        for mode in ("datapass", "moments"):
            with pytest.raises(ValueError):
                run_quietly(ica.robustica, x, mode=mode, **options)
        return 0
    runs = {mode: run_quietly(ica.robustica, x, mode=mode, **options) for mode in MODES}
    compared = well_conditioned_prefix(x, expected, options)
    counted = ~fixed_by_deflation(expected, options)[:compared]
    if iteration_slack == 0:
        # a rounding-level gradient: whether its norm falls below eps (zero step) is a coin flip
        counted &= ~rounding_level_gradients(x, options)[:compared]
    for mode, result in runs.items():
        errors = source_errors(result, expected)[:compared]
        report(f"{mode}: errors {errors}, n_iter {result.n_iter} vs {expected.n_iter}")
        assert np.all(errors < tolerance), mode
        slack = np.abs(result.n_iter - expected.n_iter)[:compared][counted]
        assert np.all(slack <= iteration_slack), mode
    between = source_errors(runs["moments"], runs["datapass"])[:compared]
    assert np.all(between < tolerance)
    # auto is the tensor for real data here (n <= 12 channels): the very same numbers
    np.testing.assert_array_equal(runs["auto"].sources, runs["moments"].sources)
    return compared


@settings(max_examples=60, deadline=None)
@given(mixtures(complex_=st.just(False)), st.data(), st.integers(1, 8), st.booleans())
def test_fixed_trajectories_agree_in_every_mode(mixture, data, max_iter, early_stop):
    n = mixture.x.shape[0]
    options = data.draw(robustica_options(n, False))
    options.update(tol=-1.0, max_iter=max_iter, stop_on_small_gradient=early_stop)
    note(repr(mixture))
    compare_modes(mixture.x, options, FIXED_TOLERANCE, iteration_slack=0)


def test_an_update_cancelled_by_the_projector_is_not_compared():
    """A five-sample record hypothesis found: the second source starts on a stationary point,
    the line search along the rounding-noise gradient heads back to the first source, and
    P (w + μ g) cancels to ~1e-14. Every implementation then normalises a different random
    vector, so that source is excluded; the first must still agree."""
    x = np.array([
        [1.055003681825197, -0.1695032596696474, 2.5718593803663032, 1.4481217566311595,
         -4.905481559153012],
        [3.7167817891163173, -0.6016926056995392, 1.2609976355848798, -4.757553773954127,
         0.3814669549524692],
        [0.5951401187838226, -5.458684336807727, 0.4100339527636712, 0.610120424212807,
         3.8433898410474265],
    ])  # fmt: skip
    options = {"n_sources": 2, "prewhiten": True, "deflation": "orthogonalization",
               "dimred": False, "kurtsign": None, "tol": -1.0, "max_iter": 4,
               "stop_on_small_gradient": False}  # fmt: skip
    assert noise_driven_prefix(x, options) == 1
    datapass = run_quietly(ica.robustica, x, mode="datapass", **options)
    expected = run_quietly(reference.robustica, x, **options)
    assert source_errors(datapass, expected)[1] > 1e-3  # the excluded source really is noise
    assert compare_modes(x, options, FIXED_TOLERANCE, iteration_slack=0) == 1


@settings(max_examples=40, deadline=None)
@given(mixtures(complex_=st.just(False), large=5000), st.data(), st.sampled_from([1e-2, 1e-3]))
def test_converged_runs_agree_in_every_mode(mixture, data, tol):
    n, n_samples = mixture.x.shape
    options = data.draw(robustica_options(n, False))
    options.update(tol=tol, max_iter=200)
    note(repr(mixture))
    tolerance = max(FIXED_TOLERANCE, 100 * tol / np.sqrt(n_samples))
    compare_modes(mixture.x, options, tolerance, iteration_slack=1)


def test_well_posed_problem_gives_identical_iteration_counts():
    x = make_mixture(5, 5, 20_000, kinds=("uniform", "laplace", "sine", "student5", "arcsine")).x
    options = {"stop_on_small_gradient": True}
    moments = ica.robustica(x, mode="moments", **options)
    datapass = ica.robustica(x, mode="datapass", **options)
    np.testing.assert_array_equal(moments.n_iter, datapass.n_iter)
    assert np.all(source_errors(moments, datapass) < 1e-10)
    np.testing.assert_allclose(moments.mixing, datapass.mixing, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(
        moments.whitening.eigenvalues, datapass.whitening.eigenvalues, rtol=1e-12
    )


@pytest.mark.parametrize("layout", LAYOUTS)
def test_every_layout_gives_the_same_moment_result(layout):
    x = make_mixture(21, 4, 9000).x  # > 2 chunks, a ragged last one
    expected = ica.robustica(x, mode="moments")
    actual = ica.robustica(with_layout(x, layout), mode="moments")
    np.testing.assert_array_equal(actual.n_iter, expected.n_iter)
    np.testing.assert_allclose(actual.sources, expected.sources, rtol=0, atol=1e-12)
    np.testing.assert_allclose(actual.extracting, expected.extracting, rtol=0, atol=1e-12)


def test_results_do_not_depend_on_the_thread_count():
    script = textwrap.dedent(
        """
        import sys
        sys.path.insert(0, sys.argv[1])
        import numpy as np
        from strategies import make_mixture
        from effprof import ica
        x = make_mixture(3, 6, 100_000).x
        for mode in ("moments", "datapass"):
            r = ica.robustica(x, mode=mode)
            sys.stdout.buffer.write(r.sources.tobytes() + r.extracting.tobytes())
        """
    )
    tests_dir = os.path.dirname(__file__)
    outputs = []
    for threads in ("1", "2"):
        env = {**os.environ, "RAYON_NUM_THREADS": threads}
        run = subprocess.run(
            [sys.executable, "-c", script, tests_dir], env=env, capture_output=True, check=True
        )
        outputs.append(run.stdout)
    assert len(outputs[0]) > 0
    assert outputs[0] == outputs[1]


def test_complex_data_use_the_data_passes():
    x = make_mixture(8, 3, 3000, complex_=True).x
    auto = ica.robustica(x)
    datapass = ica.robustica(x, mode="datapass")
    np.testing.assert_array_equal(auto.sources, datapass.sources)
    with pytest.raises(ValueError, match="mode='moments' supports real data only"):
        ica.robustica(x, mode="moments")


@pytest.mark.parametrize("mode", ["fast", "", "MOMENTS"])
def test_unknown_modes_are_rejected(mode):
    x = make_mixture(1, 3, 500).x
    with pytest.raises(ValueError, match="mode must be one of"):
        ica.robustica(x, mode=mode)
    with pytest.raises(ValueError, match="mode must be one of 'auto', 'datapass', 'moments'"):
        _core.robustica(x, mode=mode)


@pytest.mark.parametrize("mode", ["datapass", "moments"])
def test_bad_data_are_rejected_in_every_mode(mode):
    x = make_mixture(2, 3, 10_000).x
    x[1, 7000] = np.nan
    with pytest.raises(ValueError, match="channel 1, sample 7000"):
        _core.robustica(x, mode=mode)
    duplicate = make_mixture(2, 3, 10_000).x
    duplicate[2] = duplicate[0]
    with pytest.raises(ValueError, match="channels 0 and 2 are duplicates"):
        _core.robustica(duplicate, mode=mode)
    constant = make_mixture(2, 3, 10_000).x
    constant[1] = 2.5
    with pytest.raises(ValueError, match="channel 1 is constant"):
        _core.robustica(constant, mode=mode)


def test_sources_are_a_fresh_writable_array():
    x = make_mixture(4, 3, 5000).x
    raw = _core.robustica(x)
    sources = raw["sources"]
    assert sources.shape == (3, 5000)
    assert sources.flags.c_contiguous and sources.flags.writeable
    # its memory belongs to the core's buffer owner (recycled once the array is released)
    assert type(sources.base).__name__ == "RecycledBuffer"
    assert not np.may_share_memory(sources, x)
    xc = x - x.mean(axis=1, keepdims=True)
    v = raw["whitening"][1].T @ raw["extracting"]  # x-space extracting vectors
    np.testing.assert_allclose(sources, v.T @ xc, atol=1e-10 * np.abs(sources).max())
