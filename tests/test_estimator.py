"""The scikit-learn style estimator :class:`effprof.RobustICA` (samples × features)."""

from __future__ import annotations

import numpy as np
import pytest
from strategies import amari_index, make_mixture

from effprof import RobustICA, ica


@pytest.fixture
def mixture():
    return make_mixture(5, 3, 4000, kinds=("uniform", "laplace", "student5"))


def test_fit_transform_separates(mixture):
    model = RobustICA()
    sources = model.fit_transform(mixture.x.T)
    assert sources.shape == (4000, 3)
    assert model.components_.shape == (3, 3)
    assert model.mixing_.shape == (3, 3)
    assert model.mean_.shape == (3,)
    # scikit-learn's convention (FastICA): the largest count; per source in result_.n_iter
    assert model.n_iter_ == int(model.result_.n_iter.max()) and model.converged_.all()
    assert model.result_.n_iter.shape == (3,) and model.n_components_ == 3
    assert amari_index(model.components_ @ mixture.a) < 0.05
    # transform of the training data gives the fitted sources
    np.testing.assert_allclose(model.transform(mixture.x.T), sources, atol=1e-9)


def test_matches_the_function_api(mixture):
    model = RobustICA(kurtsign=[1, 0, 0]).fit(mixture.x.T)
    result = ica.robustica(mixture.x, kurtsign=[1, 0, 0])
    np.testing.assert_allclose(model.transform(mixture.x.T), result.sources.T, atol=1e-9)
    np.testing.assert_allclose(model.mixing_, result.mixing)
    np.testing.assert_array_equal(model.result_.n_iter, result.n_iter)


@pytest.mark.parametrize(
    "params",
    [
        {},
        {"whiten": False},
        {"deflation": "regression"},
        {"deflation": "regression", "dimred": True},
        {"random_state": 3},
    ],
    ids=["default", "no-whiten", "regression", "dimred", "random-init"],
)
def test_transform_and_inverse_transform_round_trip(mixture, params):
    data = mixture.x.T
    model = RobustICA(**params).fit(data)
    sources = model.transform(data)
    np.testing.assert_allclose(model.fit_transform(data), sources, atol=1e-9)
    np.testing.assert_allclose(model.inverse_transform(sources), data, atol=1e-9)


def test_complex_round_trip():
    mixture = make_mixture(2, 3, 3000, complex_=True)
    model = RobustICA(random_state=0).fit(mixture.x.T)
    sources = model.transform(mixture.x.T)
    assert np.iscomplexobj(sources)
    np.testing.assert_allclose(model.inverse_transform(sources), mixture.x.T, atol=1e-9)


def test_reduced_number_of_components(mixture):
    model = RobustICA(n_components=2).fit(mixture.x.T)
    sources = model.transform(mixture.x.T)
    assert sources.shape == (4000, 2)
    assert model.components_.shape == (2, 3) and model.mixing_.shape == (3, 2)
    # the reconstruction is the projection onto two sources: better than nothing, not exact
    residual = model.inverse_transform(sources) - mixture.x.T
    centred = mixture.x.T - mixture.x.T.mean(axis=0)
    assert np.linalg.norm(residual) < np.linalg.norm(centred)


def test_random_state_gives_a_random_reproducible_start(mixture):
    first = RobustICA(random_state=1, tol=-1, max_iter=1).fit(mixture.x.T)
    again = RobustICA(random_state=1, tol=-1, max_iter=1).fit(mixture.x.T)
    identity = RobustICA(tol=-1, max_iter=1).fit(mixture.x.T)
    np.testing.assert_array_equal(first.components_, again.components_)
    assert not np.allclose(first.components_, identity.components_)
    generator = RobustICA(random_state=np.random.default_rng(1), tol=-1, max_iter=1)
    np.testing.assert_allclose(generator.fit(mixture.x.T).components_, first.components_)


def test_get_and_set_params():
    model = RobustICA(n_components=2, tol=1e-4)
    params = model.get_params()
    assert params == {
        "n_components": 2,
        "kurtsign": None,
        "tol": 1e-4,
        "max_iter": 1000,
        "whiten": True,
        "deflation": "orthogonalization",
        "dimred": False,
        "w_init": None,
        "random_state": None,
    }
    assert model.set_params(max_iter=50, deflation="regression") is model
    assert model.max_iter == 50 and model.deflation == "regression"
    with pytest.raises(ValueError, match=r"invalid parameter 'n_sources'.*n_components"):
        model.set_params(n_sources=2)
    assert RobustICA(**params).get_params() == params
    expected = "RobustICA(n_components=2, tol=0.0001, max_iter=50, deflation='regression')"
    assert repr(model) == expected


def test_constructor_does_not_validate_but_fit_does(mixture):
    model = RobustICA(deflation="nonsense")  # scikit-learn convention: validate in fit
    with pytest.raises(ValueError, match="unknown deflation"):
        model.fit(mixture.x.T)
    with pytest.raises(ValueError, match="out of range"):
        RobustICA(n_components=5).fit(mixture.x.T)


def test_not_fitted_and_wrong_widths(mixture):
    model = RobustICA()
    with pytest.raises(ValueError, match="not fitted"):
        model.transform(mixture.x.T)
    model.fit(mixture.x.T)
    with pytest.raises(ValueError, match="2 features, but RobustICA is expecting 3 features"):
        model.transform(mixture.x.T[:, :2])
    with pytest.raises(ValueError, match="model has 3 sources"):
        model.inverse_transform(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"\(samples, features\).*Reshape your data"):
        model.fit(mixture.x[0])


def test_sklearn_clone_and_pipeline(mixture):
    pytest.importorskip("sklearn")
    from sklearn.base import clone
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    model = RobustICA(n_components=3, kurtsign=[1, 0, 0], random_state=0)
    copy = clone(model)
    assert copy is not model and copy.get_params() == model.get_params()
    pipeline = make_pipeline(StandardScaler(), RobustICA(random_state=0))
    sources = pipeline.fit_transform(mixture.x.T)
    assert sources.shape == (4000, 3)
    np.testing.assert_allclose(pipeline.transform(mixture.x.T), sources, atol=1e-9)
    pipeline.set_params(robustica__max_iter=20)
    assert pipeline.named_steps["robustica"].max_iter == 20


# ------------------------------------------------------------------ scikit-learn's contract


def _expected_failed_checks(estimator):
    return {
        "check_complex_data": "complex input is supported on purpose: RobustICA separates "
        "complex signals (see the RobustICA docstring)"
    }


try:
    from sklearn.utils.estimator_checks import parametrize_with_checks
except ImportError:  # pragma: no cover - scikit-learn is a test dependency
    parametrize_with_checks = None

if parametrize_with_checks is not None:
    import warnings

    with warnings.catch_warnings():
        # it follows the contract without inheriting from BaseEstimator, on purpose
        warnings.filterwarnings("ignore", message=".*does not inherit from", category=UserWarning)
        _checks = parametrize_with_checks(
            [RobustICA()], expected_failed_checks=_expected_failed_checks
        )

    @_checks
    def test_sklearn_estimator_checks(estimator, check):
        check(estimator)


def test_complex_input_is_accepted_on_purpose():
    mixture = make_mixture(4, 2, 2000, complex_=True)
    assert np.iscomplexobj(RobustICA(random_state=0).fit_transform(mixture.x.T))
    assert "check_complex_data" in (RobustICA.__doc__ or "")


def test_not_fitted_error_is_sklearns(mixture):
    from sklearn.exceptions import NotFittedError

    with pytest.raises(NotFittedError, match="not fitted yet"):
        RobustICA().transform(mixture.x.T)
    with pytest.raises(NotFittedError):
        RobustICA().get_feature_names_out()
    assert issubclass(ica.NotFittedError, ValueError) and issubclass(
        ica.NotFittedError, AttributeError
    )


@pytest.mark.parametrize("value", [True, "unit-variance", "arbitrary-variance"])
def test_whiten_accepts_sklearns_values(mixture, value):
    model = RobustICA(whiten=value, random_state=0).fit(mixture.x.T)
    reference = RobustICA(whiten=True, random_state=0).fit(mixture.x.T)
    np.testing.assert_allclose(model.components_, reference.components_)
    with pytest.raises(ValueError, match="whiten must be True, False, 'unit-variance'"):
        RobustICA(whiten="yes").fit(mixture.x.T)


def test_w_init_in_sklearns_orientation(mixture):
    rng = np.random.default_rng(4)
    rows = rng.standard_normal((2, 2))  # (n_components, dim): one row per source
    model = RobustICA(n_components=2, w_init=rows, tol=-1, max_iter=1).fit(mixture.x.T)
    direct = ica.robustica(mixture.x, n_sources=2, w_init=rows.T, tol=-1, max_iter=1)
    np.testing.assert_allclose(model.transform(mixture.x.T), direct.sources.T, atol=1e-9)
    # without whitening dim = n_features: a (3, 2) array is the column layout, named as such
    with pytest.raises(ValueError, match=r"\(n_components, dim\) = \(2, 3\).*transpose"):
        RobustICA(n_components=2, whiten=False, w_init=rng.standard_normal((3, 2))).fit(mixture.x.T)


def test_n_components_as_a_variance_fraction():
    rng = np.random.default_rng(2)
    sources = rng.uniform(-1, 1, (3, 3000)) * np.array([[10.0], [5.0], [0.01]])
    data = (rng.standard_normal((4, 3)) @ sources).T
    variance = np.sort(np.linalg.eigvalsh(np.cov(data.T)))[::-1]
    cumulative = np.cumsum(variance) / variance.sum()
    expected = int(np.searchsorted(cumulative, 0.95) + 1)
    model = RobustICA(n_components=0.95, random_state=0).fit(data)
    assert model.n_components_ == expected < 4
    assert model.transform(data).shape == (3000, expected)
    # rank 3: all the variance is in three components, the fourth (zero variance) is dropped
    assert RobustICA(n_components=1.0).fit(data).n_components_ == 3
    with pytest.raises(ValueError, match=r"fraction of the explained variance.*\(0, 1\]"):
        RobustICA(n_components=1.5).fit(data)


def test_feature_names_and_set_output(mixture):
    pd = pytest.importorskip("pandas")
    frame = pd.DataFrame(mixture.x.T, columns=["acc_l", "acc_r", "acc_mid"])
    model = RobustICA(random_state=0).set_output(transform="pandas")
    out = model.fit_transform(frame)
    assert list(model.feature_names_in_) == ["acc_l", "acc_r", "acc_mid"]
    assert list(out.columns) == ["robustica0", "robustica1", "robustica2"]
    assert list(model.get_feature_names_out()) == list(out.columns)
    np.testing.assert_allclose(model.set_output(transform="default").transform(frame), out)
    with pytest.raises(ValueError, match="feature names should match"):
        model.transform(frame.rename(columns={"acc_l": "left"}))
    with pytest.raises(ValueError, match="transform must be one of"):
        model.set_output(transform="excel")


def test_convergence_warning_shares_sklearns_base(mixture):
    from sklearn.exceptions import ConvergenceWarning as SklearnConvergenceWarning

    base = SklearnConvergenceWarning.__mro__[1]
    assert issubclass(ica.ConvergenceWarning, base)
    with pytest.warns(UserWarning, match="max_iter"):
        RobustICA(max_iter=1, tol=1e-12).fit(mixture.x.T)
