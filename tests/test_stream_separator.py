"""effprof.StreamSeparator: online RobustICA over chunks (rust/ica/stream.rs)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import effprof
from effprof import StreamSeparator, mixtures


def mixture(n: int = 3, T: int = 60_000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Offset channels of independent sources and the sources (effprof.mixtures, shared with
    benches/online_ica.py)."""
    x, s, _ = mixtures.mixture(n, T, seed)
    return x, s


def push_all(sep: StreamSeparator, x: np.ndarray, lengths) -> np.ndarray:
    out = []
    t = 0
    for m in lengths:
        if t >= x.shape[1]:
            break
        out.append(sep.push(x[:, t : t + m]))
        t += m
    if t < x.shape[1]:
        out.append(sep.push(x[:, t:]))
    return np.concatenate(out, axis=1)


def abs_corr(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a - a.mean(axis=1, keepdims=True)
    b = b - b.mean(axis=1, keepdims=True)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    return a @ b.T


def test_nan_and_not_ready_before_the_first_update():
    x, _ = mixture(T=10_000)
    sep = StreamSeparator(3, update_every=1024)
    assert not sep.ready and sep.n_seen == 0
    y = sep.push(x[:, :1000])
    assert y.shape == (3, 1000) and np.isnan(y).all()
    assert np.isnan(sep.separating).all() and np.isnan(sep.mixing).all()
    assert not sep.ready
    y = sep.push(x[:, 1000:2000])
    assert sep.ready and sep.n_seen == 2000
    assert np.isnan(y[:, :24]).all() and np.isfinite(y[:, 24:]).all()
    assert sep.separating.shape == (3, 3) and sep.mixing.shape == (3, 3)


def test_defaults_match_batch_robustica_on_a_stationary_mixture():
    x, s = mixture(T=100_000, seed=3)
    sep = StreamSeparator(3)
    rng = np.random.default_rng(0)
    y = push_all(sep, x, rng.integers(1, 9000, size=200))
    batch = effprof.robustica(x).sources
    assert sep.ready and sep.n_restarts == 0
    tail = slice(20_000, None)
    c = np.abs(abs_corr(y[:, tail], batch[:, tail]))
    assert (c.max(axis=1) >= 0.99).all(), c
    # the final separation applied to the whole record is the batch one
    final = sep.separating @ (x - sep.mean[:, None])
    c = np.abs(abs_corr(final, batch))
    assert (c.max(axis=1) >= 0.999).all(), c
    # and both recover the true sources
    assert (np.abs(abs_corr(y[:, tail], s[:, tail])).max(axis=1) >= 0.98).all()


def test_continuity_over_1000_random_chunks_no_permutation_or_sign_flip():
    x, s = mixture(T=400_000, seed=5)
    sep = StreamSeparator(3)
    rng = np.random.default_rng(1)
    lengths = rng.integers(1, 800, size=1000)
    y = push_all(sep, x[:, : int(lengths.sum())], lengths)
    assert sep.n_updates >= 50
    start = 8192
    matches = []
    for t0 in range(start, y.shape[1] - 4096, 4096):
        c = abs_corr(y[:, t0 : t0 + 4096], s[:, t0 : t0 + 4096])
        best = np.abs(c).argmax(axis=1)
        signs = np.sign(c[np.arange(3), best])
        matches.append((tuple(best), tuple(signs)))
    assert len(set(matches)) == 1, set(matches)
    assert sorted(matches[0][0]) == [0, 1, 2]
    # smooth: no jump between consecutive samples larger than the data's own
    dy = np.abs(np.diff(y[:, start:], axis=1)).max()
    ds = np.abs(np.diff(s, axis=1)).max()
    assert dy < 3 * ds


def test_one_sample_chunks_and_one_big_chunk_agree():
    x, _ = mixture(T=100_000, seed=7)
    whole = StreamSeparator(3, update_every=2048).push(x)
    sep = StreamSeparator(3, update_every=2048)
    single = np.empty_like(whole)
    for t in range(x.shape[1]):
        sep.push(x[:, t : t + 1], out=single[:, t : t + 1])
    np.testing.assert_array_equal(single, whole)


def test_resume_from_state_dict_and_pickle_is_bit_identical():
    x, _ = mixture(T=50_000, seed=9)
    ref = StreamSeparator(3, update_every=1000, forgetting=0.9999)
    expected = push_all(ref, x, [12_345, 30_000])
    first = StreamSeparator(3, update_every=1000, forgetting=0.9999)
    head = first.push(x[:, :12_345])
    state = first.state_dict()
    resumed = StreamSeparator.from_state(state)
    unpickled = pickle.loads(pickle.dumps(first))
    assert isinstance(unpickled, StreamSeparator) and unpickled.n_seen == 12_345
    for other in (resumed, unpickled, first):
        rest = other.push(x[:, 12_345:])
        np.testing.assert_array_equal(np.concatenate([head, rest], axis=1), expected)
    with pytest.raises(ValueError, match="state"):
        StreamSeparator.from_state({"version": 1})


@pytest.mark.parametrize(
    "bad, error, message",
    [
        (lambda x: x[:2], ValueError, "2 channels"),
        (lambda x: np.where(np.arange(x.shape[1]) == 77, np.nan, x), ValueError, "sample 77"),
        (lambda x: np.where(np.arange(x.shape[1]) == 5, np.inf, x), ValueError, "sample 5"),
        (lambda x: x.astype(np.float32), TypeError, "float32"),
        (lambda x: x.astype(np.int64), TypeError, "int64"),
        (lambda x: x[0], ValueError, "2-D"),
        (lambda x: x.tolist(), TypeError, "numpy array"),
    ],
)
def test_a_bad_chunk_raises_and_changes_nothing(bad, error, message):
    x, _ = mixture(T=30_000, seed=11)
    sep = StreamSeparator(3, update_every=2048)
    ref = StreamSeparator(3, update_every=2048)
    sep.push(x[:, :10_000])
    ref.push(x[:, :10_000])
    before = sep.state_dict()
    with pytest.raises(error, match=message):
        sep.push(bad(x[:, 10_000:12_000]))
    after = sep.state_dict()
    assert before.keys() == after.keys()
    for key in before:
        np.testing.assert_array_equal(np.asarray(before[key]), np.asarray(after[key]), key)
    expected = ref.push(x[:, 10_000:])
    np.testing.assert_array_equal(sep.push(x[:, 10_000:]), expected)


def test_out_dtype_and_layouts():
    x, _ = mixture(T=20_000, seed=13)
    ref = StreamSeparator(3, update_every=1024).push(x)
    # a samples x channels (interleaved) buffer read through its transpose, in place
    interleaved = np.ascontiguousarray(x.T)
    np.testing.assert_array_equal(StreamSeparator(3, update_every=1024).push(interleaved.T), ref)
    out = np.empty((3, x.shape[1]))
    sep = StreamSeparator(3, update_every=1024)
    assert sep.push(x, out=out) is out
    np.testing.assert_array_equal(out, ref)
    with pytest.raises(ValueError, match="shape"):
        StreamSeparator(3).push(x, out=np.empty((3, 5)))
    with pytest.raises(TypeError, match="float64"):
        StreamSeparator(3).push(x, out=np.empty((3, x.shape[1]), dtype=np.float32))
    # float32 stream: float32 in and out, close to the float64 one
    sep32 = StreamSeparator(3, update_every=1024, dtype=np.float32)
    y32 = sep32.push(x.astype(np.float32))
    assert y32.dtype == np.float32 and sep32.dtype == np.float32
    # (the input differs by float32 rounding: the iterations stop at a slightly different point,
    # and the first separation's signs are arbitrary, so may differ; later ones follow it)
    c = abs_corr(y32[:, 1024:].astype(np.float64), ref[:, 1024:])
    assert (np.abs(np.diag(c)) > 0.999).all(), c
    assert sep.flush().shape == (3, 0)


def test_window_forgetting_reset_and_options():
    x, _ = mixture(T=20_000, seed=15)
    for kwargs in ({"window": 8192}, {"forgetting": 0.9995}, {"n_sources": 2}):
        sep = StreamSeparator(3, update_every=1024, **kwargs)
        y = sep.push(x)
        assert sep.ready and np.isfinite(y[:, 1024:]).all()
        assert y.shape[0] == sep.n_sources
        sep.reset()
        assert sep.n_seen == 0 and not sep.ready
    for kwargs, message in [
        ({"window": 1000, "update_every": 512}, "multiple of update_every"),
        ({"forgetting": 1.5}, "forgetting"),
        ({"window": 4096, "forgetting": 0.9}, "not both"),
        ({"n_sources": 4}, "n_sources"),
        ({"update_every": 4}, "update_every"),
        ({"kurtsign": [1, 0]}, "kurtsign"),
        ({"deflation": "gram"}, "deflation"),
    ]:
        with pytest.raises(ValueError, match=message):
            StreamSeparator(3, **kwargs)
    with pytest.raises(TypeError, match="dtype"):
        StreamSeparator(3, dtype=np.int32)


def test_recovers_after_an_abrupt_change_of_the_mixing():
    x, _, a1, a2 = mixtures.abrupt_change(3, 60_000, seed=21)
    sep = StreamSeparator(3)
    push_all(sep, x[:, : 14 * 4096], [4096] * 14)
    assert sep.n_restarts == 0 and mixtures.amari_index(sep.separating @ a1) < 0.05
    push_all(sep, x[:, 14 * 4096 :], [4096] * 16)
    assert sep.n_restarts >= 1
    assert mixtures.amari_index(sep.separating @ a2) < 0.05


def test_the_shared_mixtures():
    s = mixtures.independent_sources(8, 50_000, seed=1)
    np.testing.assert_allclose(s.mean(axis=1), 0, atol=1e-12)
    np.testing.assert_allclose(s.std(axis=1), 1)
    # independent: uncorrelated, and the kurtoses alternate sub/super/sub-Gaussian
    c = np.corrcoef(s)
    assert np.abs(c - np.eye(8)).max() < 0.05
    kurt = (s**4).mean(axis=1) - 3
    assert (kurt[0::3] < -1).all() and (kurt[1::3] > 2).all() and (kurt[2::3] < -1).all()
    a = mixtures.random_mixing(5, 3)
    assert np.linalg.cond(a) < mixtures.MAX_CONDITION
    perm = np.eye(4)[[2, 0, 3, 1]] * np.array([1.0, -3.0, 0.5, 2.0])
    assert mixtures.amari_index(perm) == 0.0
    assert mixtures.amari_index(np.ones((4, 4))) == 1.0
    assert 0 < mixtures.amari_index(perm + 0.1) < 0.2
    with pytest.raises(ValueError, match="square"):
        mixtures.amari_index(np.ones((2, 3)))
