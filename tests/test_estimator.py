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
    assert model.n_iter_.shape == (3,) and model.converged_.all()
    assert amari_index(model.components_ @ mixture.a) < 0.05
    # transform of the training data gives the fitted sources
    np.testing.assert_allclose(model.transform(mixture.x.T), sources, atol=1e-9)


def test_matches_the_function_api(mixture):
    model = RobustICA(kurtsign=[1, 0, 0]).fit(mixture.x.T)
    result = ica.robustica(mixture.x, kurtsign=[1, 0, 0])
    np.testing.assert_allclose(model.transform(mixture.x.T), result.sources.T, atol=1e-9)
    np.testing.assert_allclose(model.mixing_, result.mixing)
    np.testing.assert_array_equal(model.n_iter_, result.n_iter)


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
    with pytest.raises(ValueError, match="2 features, but RobustICA was fitted with 3"):
        model.transform(mixture.x.T[:, :2])
    with pytest.raises(ValueError, match="model has 3 sources"):
        model.inverse_transform(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"\(samples, features\)"):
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
