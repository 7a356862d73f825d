"""The Rust core against the pure-NumPy reference on random inputs.

Both implement the same iteration, so with the same data and initialisation they must produce
the same extracting vectors, sources and iteration counts, up to rounding and the sign (real
data) or unit-modulus phase (complex data) of each source.

Rounding differences are amplified where the reference iteration itself is ill-conditioned. The
main case is spec §7: once the projected gradient of a source is at rounding level (its norm
~1e-15, still above eps), the reference normalises it and steps along that rounding-noise
direction, which moves the extracting vector by up to ~1e-4 (in a 2-D subspace the exact line
search reaches the optimum in one step, so this happens from the second iteration on; with
regression deflation the last source of a full-rank extraction sees rank-1 data and a flat
contrast). A near-tie between two step candidates flips with the last bit, too.

Such sources are identified with the reference alone, by re-running it on data perturbed well
above rounding level (relative 1e-13): a source whose reference result moves by more than 1e-10
is ill-conditioned, and it and every source deflated after it are excluded from the comparison
(``event`` reports how often). One case is also identified directly, because a few perturbations
can land the same way by chance: an update that the deflation projector cancelled to rounding
level (``noise_driven_prefix``). The sources that remain must agree to 1e-9 relative. With
``stop_on_small_gradient=True`` there are no noise steps and well-posed problems compare in full.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import event, given, note
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context
from strategies import LAYOUTS, make_mixture, mixtures, robustica_options, with_layout

from effprof import ica, reference
from effprof._validation import check_options

PERTURBATION = 1e-13
ILL_CONDITIONED = 1e-10
FIXED_TOLERANCE = 1e-9
CANCELLED = 1e-8  # an update that shrank this much under the projection is rounding noise


def row_errors(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Relative distance of each row of ``a`` to the same row of ``b`` up to sign/phase."""
    errors = np.zeros(a.shape[0])
    for j, (row_a, row_b) in enumerate(zip(a, b, strict=True)):
        inner = np.vdot(row_b, row_a)
        phase = inner / abs(inner) if abs(inner) > 0 else 1.0
        scale = max(np.linalg.norm(row_b), np.finfo(float).tiny)
        errors[j] = np.linalg.norm(row_a - phase * row_b) / scale
    return errors


def source_errors(a: ica.RobustICAResult, b: ica.RobustICAResult) -> np.ndarray:
    """Per-source discrepancy: the worse of the sources and the extracting vectors."""
    return np.maximum(row_errors(a.sources, b.sources), row_errors(a.extracting.T, b.extracting.T))


def run_quietly(function, x, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ica.ConvergenceWarning)
        return function(x, **options)


def well_conditioned_prefix(x: np.ndarray, expected: ica.RobustICAResult, options: dict) -> int:
    """Number of leading sources whose reference result is stable under tiny perturbations.

    Two independent perturbations: a noise-driven outcome (e.g. whether a rounding-level gradient
    falls below eps) can coincide once by chance.
    """
    values = x.astype(np.complex128 if np.iscomplexobj(x) else np.float64)
    stable = np.ones(expected.n_iter.size, dtype=bool)
    for seed in (0, 1):
        rng = np.random.default_rng(seed)
        perturbed = values * (1.0 + PERTURBATION * rng.standard_normal(values.shape))
        try:
            moved = run_quietly(reference.robustica, perturbed, **options)
        except ValueError:
            return 0
        stable &= source_errors(moved, expected) < ILL_CONDITIONED
        same_count = (moved.n_iter == expected.n_iter) & (moved.converged == expected.converged)
        stable &= same_count | fixed_by_deflation(expected, options)
    prefix = int(np.argmin(stable)) if not stable.all() else stable.size
    return min(prefix, noise_driven_prefix(values, options))


def fixed_by_deflation(result: ica.RobustICAResult, options: dict) -> np.ndarray:
    """Sources whose extracting vector lives in a 1-D space, fixed up to sign by the deflation.

    Their gradient is pure rounding noise, so whether it falls below eps (a zero step, which
    stops the loop and counts as converged) is a coin flip: iteration counts and convergence
    flags of these sources are not comparable, their sources and vectors are.
    """
    dim, k = result.extracting.shape
    remaining = np.arange(dim, dim - k, -1)  # dimension of the search space of each source
    if options.get("deflation") == "regression":
        return remaining == 1 if options.get("dimred") else np.zeros(k, dtype=bool)
    return remaining == 1


def reference_trace(x: np.ndarray, options: dict) -> list[list[tuple[float, float]]]:
    """(gradient norm, share of the update that survives the projection) of every reference
    iteration, per source."""
    values = x.astype(np.complex128 if np.iscomplexobj(x) else np.float64)
    defaults = {"n_sources": None, "kurtsign": None, "tol": 1e-3, "max_iter": 1000,
                "prewhiten": True, "deflation": "orthogonalization", "dimred": False,
                "w_init": None, "stop_on_small_gradient": False}  # fmt: skip
    checked = check_options(values, **{**defaults, **options})
    trace: list[tuple[int, float, float, float]] = []
    run_quietly(lambda v, **o: reference._robustica(v, checked, trace), values)
    k = checked["n_sources"]
    return [[(g, kept) for source, g, _, kept in trace if source == j] for j in range(k)]


def rounding_level_gradients(x: np.ndarray, options: dict) -> np.ndarray:
    """Sources whose projected gradient reached rounding level (1e-10 of its largest value).

    From then on the reference steps along noise, and whether a gradient or step happens to be
    exactly negligible (a zero step stops the loop and counts as converged) is a coin flip, so
    the iteration counts and flags of these sources are not comparable in fixed-trajectory runs.
    """
    norms = [[g for g, _ in source] for source in reference_trace(x, options)]
    return np.array([min(g) <= 1e-10 * max(g) or max(g) < 1e-12 for g in norms])


def noise_driven_prefix(x: np.ndarray, options: dict) -> int:
    """Number of leading sources before the first one whose update the projection cancelled.

    At a stationary point the kurtosis gradient lies in the span of the vectors already
    extracted (it is orthogonal to ``w``, the contrast being scale-invariant), so ``P g`` is the
    rounding error of ``P`` itself: a random direction, not in the range of ``P``. The line
    search along it can then pick the step that heads back to the extracted source, and
    ``P (w + μ g)`` cancels to rounding level (e.g. ‖·‖ ≈ 1e-14 in a five-sample record):
    normalised, that is a random vector, different in every implementation. That source and
    every one deflated after it are not comparable, even one that the deflation otherwise fixes
    up to sign. (The perturbation test usually finds these too, but is fooled when a few
    perturbations land the same way.)
    """
    trace = reference_trace(x, options)
    for j, source in enumerate(trace):
        if any(kept < CANCELLED for _, kept in source):
            return j
    return len(trace)


def compare(x: np.ndarray, options: dict, tolerance: float, iteration_slack: int) -> int:
    """Assert that the core agrees with the reference; return the number of sources compared."""
    try:
        expected = run_quietly(reference.robustica, x, **options)
    except ValueError as error:
        # degenerate draws (e.g. collinear channels with very few samples): both must refuse
        with pytest.raises(ValueError):
            run_quietly(ica.robustica, x, **options)
        report(f"both reject: {error}", f"both reject: {str(error)[:40]}")
        return 0
    actual = run_quietly(ica.robustica, x, **options)
    assert actual.sources.shape == expected.sources.shape
    assert actual.extracting.shape == expected.extracting.shape
    assert actual.mixing.shape == expected.mixing.shape
    assert actual.sources.dtype == expected.sources.dtype
    np.testing.assert_allclose(actual.mean, expected.mean, rtol=1e-12, atol=1e-12 * _scale(x))
    if expected.whitening is not None:
        np.testing.assert_allclose(
            actual.whitening.eigenvalues, expected.whitening.eigenvalues, rtol=1e-9,
            atol=1e-12 * expected.whitening.eigenvalues[0],
        )  # fmt: skip

    compared = well_conditioned_prefix(x, expected, options)
    k = expected.sources.shape[0]
    errors = source_errors(actual, expected)
    report(
        f"compared {compared}/{k}; errors {errors}; n_iter {actual.n_iter} {expected.n_iter}",
        f"compared {'all' if compared == k else 'some' if compared else 'no'} sources",
    )
    assert np.all(errors[:compared] < tolerance)
    counted = ~fixed_by_deflation(expected, options)[:compared]
    if iteration_slack == 0:
        counted &= ~rounding_level_gradients(x, options)[:compared]
    difference = np.abs(actual.n_iter[:compared] - expected.n_iter[:compared])[counted]
    assert np.all(difference <= iteration_slack)
    if iteration_slack == 0:
        np.testing.assert_array_equal(
            actual.converged[:compared][counted], expected.converged[:compared][counted]
        )
    if compared == k:
        # the mixing estimate follows from the sources
        np.testing.assert_allclose(
            row_errors(actual.mixing.T, expected.mixing.T), 0, atol=max(tolerance, 1e-8) * 10
        )
    return compared


def report(text: str, statistic: str | None = None) -> None:
    """Hypothesis note/event when running under hypothesis (they are invalid elsewhere)."""
    if currently_in_test_context():
        note(text)
        if statistic is not None:
            event(statistic)


def _scale(x: np.ndarray) -> float:
    return float(np.max(np.abs(x)))


@given(mixtures(), st.data(), st.integers(1, 10), st.booleans())
def test_fixed_trajectories_agree(mixture, data, max_iter, early_stop):
    n = mixture.x.shape[0]
    options = data.draw(robustica_options(n, np.iscomplexobj(mixture.x)))
    options.update(tol=-1.0, max_iter=max_iter, stop_on_small_gradient=early_stop)
    note(repr(mixture))
    compare(mixture.x, options, FIXED_TOLERANCE, iteration_slack=0)


@given(mixtures(large=5000), st.data(), st.sampled_from([1e-2, 1e-3, 1e-4]))
def test_converged_runs_agree_to_the_termination_tolerance(mixture, data, tol):
    n, n_samples = mixture.x.shape
    options = data.draw(robustica_options(n, np.iscomplexobj(mixture.x)))
    options.update(tol=tol, max_iter=200)
    note(repr(mixture))
    # an extra iteration moves w by about tol_s = tol / sqrt(T) or less
    tolerance = max(FIXED_TOLERANCE, 100 * tol / np.sqrt(n_samples))
    compare(mixture.x, options, tolerance, iteration_slack=1)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.complex64, np.complex128])
def test_every_layout_and_dtype_gives_the_reference_result(layout, dtype):
    complex_ = np.dtype(dtype).kind == "c"
    x = with_layout(make_mixture(17, 4, 2000, complex_).x.astype(dtype), layout)
    compared = compare(x, {"tol": -1.0, "max_iter": 3}, FIXED_TOLERANCE, iteration_slack=0)
    assert compared >= 2
    compared = compare(x, {"stop_on_small_gradient": True}, 1e-6, iteration_slack=1)
    assert compared == 4


@pytest.mark.parametrize("complex_", [False, True])
@pytest.mark.parametrize("n", [1, 2, 5, 12])
def test_whitening_agrees(n, complex_):
    x = make_mixture(n, n, 3000, complex_).x
    expected = reference.whiten(x)
    actual = ica.whiten(x)
    np.testing.assert_allclose(actual.eigenvalues, expected.eigenvalues, rtol=1e-10)
    np.testing.assert_allclose(actual.mean, expected.mean, rtol=1e-12, atol=1e-14)
    # same eigenvector phase convention: equal matrices, not just equal up to phase
    np.testing.assert_allclose(actual.matrix, expected.matrix, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(actual.dewhitening, expected.dewhitening, rtol=1e-8, atol=1e-10)


TYPICAL = [
    {},
    {"deflation": "regression"},
    {"deflation": "regression", "dimred": True},
    {"prewhiten": False},
    {"n_sources": 2},
    {"kurtsign": [-1, 1, 0]},
    {"w_init": np.arange(9.0).reshape(3, 3) + np.eye(3)},
    {"deflation": "regression", "dimred": True, "w_init": np.arange(9.0).reshape(3, 3) + 1},
]
TYPICAL_IDS = ["default", "regression", "dimred", "raw", "two", "kurtsign", "w_init", "dimred-w"]


@pytest.mark.parametrize("complex_", [False, True], ids=["real", "complex"])
@pytest.mark.parametrize("options", TYPICAL, ids=TYPICAL_IDS)
def test_typical_runs_agree_in_full_when_stopping_on_small_gradients(options, complex_):
    """Well-posed problems without the rounding-noise steps: every source agrees."""
    x = make_mixture(23, 3, 10000, complex_, kinds=("uniform", "laplace", "student5")).x
    options = {**options, "stop_on_small_gradient": True}
    if complex_ and "w_init" in options:
        options["w_init"] = options["w_init"] * (1 - 0.5j)
    k = options.get("n_sources", 3)
    assert compare(x, options, 1e-6, iteration_slack=1) == k


@pytest.mark.parametrize("options", TYPICAL, ids=TYPICAL_IDS)
def test_typical_runs_agree_with_the_reference_behaviour(options):
    """Reference behaviour (stepping after a tiny gradient): the well-conditioned leading
    sources agree; at least the first one always is."""
    x = make_mixture(23, 3, 10000, kinds=("uniform", "laplace", "student5")).x
    assert compare(x, options, 1e-6, iteration_slack=1) >= 1
