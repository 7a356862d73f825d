"""Where the sources are written: a caller's ``out=`` array, or a recycled buffer.

A released sources array's memory is kept (one buffer per dtype, at least 1 MiB) and reused by
the next call of a similar size; these tests check that reuse never touches memory that is still
visible to Python, that ``out=`` gives the very same numbers as the default, and that every bad
``out`` is refused with a message that says what to pass instead.
"""

from __future__ import annotations

import gc
import mmap
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import make_mixture

import effprof
from effprof import _core, ica

# 3 x 60_000 float64 = 1.4 MiB: large enough to be kept for reuse
LONG = 60_000


def address(a: np.ndarray) -> int:
    return a.__array_interface__["data"][0]


@pytest.fixture(autouse=True)
def no_idle_buffer():
    gc.collect()
    effprof.clear_buffer_cache()
    yield
    gc.collect()
    effprof.clear_buffer_cache()


@pytest.mark.parametrize("complex_", [False, True], ids=["real", "complex"])
@pytest.mark.parametrize("mode", ["auto", "datapass"])
@pytest.mark.parametrize("n_sources", [None, 2])
def test_out_receives_exactly_the_default_sources(complex_, mode, n_sources):
    x = make_mixture(3, 3, 5000, complex_=complex_).x
    expected = ica.robustica(x, mode=mode, n_sources=n_sources)
    k = n_sources or 3
    out = np.full((k, x.shape[1]), np.nan, dtype=x.dtype)
    result = ica.robustica(x, mode=mode, n_sources=n_sources, out=out)
    assert result.sources is out
    np.testing.assert_array_equal(out, expected.sources)
    np.testing.assert_array_equal(result.mixing, expected.mixing)


def test_out_may_be_a_row_block_of_a_larger_array():
    x = make_mixture(1, 3, 4000).x
    store = np.zeros((9, x.shape[1]))
    ica.robustica(x, out=store[3:6])
    np.testing.assert_array_equal(store[3:6], ica.robustica(x).sources)
    assert not store[:3].any() and not store[6:].any()


def bad_outs(x: np.ndarray):
    t = x.shape[1]
    read_only = np.empty((3, t))
    read_only.flags.writeable = False
    return [
        (np.empty((3, t - 1)), ValueError, rf"shape \(3, {t}\).*got shape \(3, {t - 1}\)"),
        (np.empty((2, t)), ValueError, "got shape"),
        (np.empty((3, t), dtype=np.float32), TypeError, "float64.*2-D array of dtype float32"),
        (np.empty((3, t), dtype=np.complex128), TypeError, "dtype complex128"),
        (np.empty(3 * t), TypeError, "got a 1-D array"),
        (np.empty((t, 3)).T, ValueError, "non-contiguous"),
        (np.empty((3, 2 * t))[:, ::2], ValueError, "non-contiguous"),
        (read_only, ValueError, "read-only"),
        (x, ValueError, "overlaps x"),
        ([[0.0] * t] * 3, TypeError, "got list"),
    ]


def test_bad_out_arrays_are_refused_with_the_fix():
    x = np.ascontiguousarray(make_mixture(2, 3, 3000).x)
    before = x.copy()
    for out, error, message in bad_outs(x):
        with pytest.raises(error, match=message) as info:
            ica.robustica(x, out=out)
        if error is TypeError or "shape" in message or "contiguous" in message:
            assert "np.empty((3, 3000), dtype=np.float64)" in str(info.value)
    np.testing.assert_array_equal(x, before)


def test_complex_data_need_a_complex_out():
    x = make_mixture(4, 3, 3000, complex_=True).x
    with pytest.raises(TypeError, match="complex128 array of shape"):
        ica.robustica(x, out=np.empty((3, 3000)))


def test_an_invalid_n_sources_is_reported_before_out():
    x = make_mixture(5, 3, 3000).x
    with pytest.raises(ValueError, match="n_sources"):
        ica.robustica(x, n_sources=4, out=np.empty((3, 3000)))


def test_a_released_buffer_is_reused_and_clear_releases_it():
    x = make_mixture(6, 3, LONG).x
    first = ica.robustica(x)
    where, values = address(first.sources), first.sources.copy()
    del first
    gc.collect()
    second = ica.robustica(x)
    assert address(second.sources) == where
    np.testing.assert_array_equal(second.sources, values)
    del second
    gc.collect()
    assert effprof.clear_buffer_cache() == values.nbytes
    assert effprof.clear_buffer_cache() == 0


def test_memory_still_visible_to_python_is_never_reused():
    x = make_mixture(7, 3, LONG).x
    first = ica.robustica(x)
    row = first.sources[1]  # a view keeps the whole buffer alive
    expected = row.copy()
    where = address(first.sources)
    del first
    gc.collect()
    others = [ica.robustica(2.0 * x) for _ in range(3)]
    assert all(address(o.sources) != where for o in others)
    np.testing.assert_array_equal(row, expected)


def test_small_outputs_are_not_kept():
    x = make_mixture(8, 3, 2000).x
    ica.robustica(x)
    gc.collect()
    assert effprof.clear_buffer_cache() == 0


def test_a_buffer_of_another_size_is_released_not_kept_beside():
    x = make_mixture(9, 3, LONG).x
    ica.robustica(x)
    gc.collect()
    # 20 % shorter: served from the idle buffer; much shorter: the idle buffer is released first
    shorter = ica.robustica(x[:, : int(LONG * 0.81)])
    assert shorter.sources.shape == (3, int(LONG * 0.81))
    assert effprof.clear_buffer_cache() == 0
    del shorter
    gc.collect()
    half = ica.robustica(x[:, : LONG // 2])
    assert effprof.clear_buffer_cache() == 0
    np.testing.assert_array_equal(half.sources, ica.robustica(x[:, : LONG // 2]).sources)


def test_core_errors_give_the_buffer_back_unharmed():
    x = make_mixture(10, 3, LONG).x
    kept = ica.robustica(x)
    expected = kept.sources.copy()
    bad = x.copy()
    bad[1, 5] = np.nan
    for _ in range(3):
        with pytest.raises(ValueError, match="non-finite"):
            _core.robustica(bad)
    np.testing.assert_array_equal(kept.sources, expected)


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from([LONG, LONG - LONG // 10, LONG // 2, 3000]),
            st.booleans(),  # keep the result alive
            st.sampled_from(["float64", "complex128"]),
        ),
        min_size=2,
        max_size=8,
    )
)
def test_results_stay_intact_whatever_is_kept_or_released(calls):
    """Any sequence of calls of mixed sizes and dtypes, keeping or dropping each result: every
    result still alive keeps exactly its values, and each call computes the right numbers."""
    data = {
        dtype: make_mixture(11, 3, LONG, complex_=dtype == "complex128").x
        for dtype in ("float64", "complex128")
    }
    alive: list[tuple[np.ndarray, np.ndarray]] = []
    for length, keep, dtype in calls:
        x = data[dtype][:, :length]
        sources = ica.robustica(x).sources
        expected = ica.robustica(x, out=np.empty_like(sources)).sources
        np.testing.assert_array_equal(sources, expected)
        if keep:
            alive.append((sources, expected))
        del sources
        gc.collect()
        for kept, values in alive:
            np.testing.assert_array_equal(kept, values)


def test_out_over_the_same_memory_as_x_through_another_object_is_refused(tmp_path):
    # Two np.frombuffer views of one buffer are different objects (different bases) over the
    # same bytes: the check compares address ranges, not owners.
    x0 = np.ascontiguousarray(make_mixture(2, 3, 3000).x)
    t = x0.shape[1]
    buffer = bytearray(x0.tobytes() + bytes(8 * t))
    x = np.frombuffer(buffer, dtype=np.float64, count=3 * t).reshape(3, t)
    before = x.copy()
    for offset_rows in (0, 1):  # the same bytes, and a partial overlap shifted by one row
        alias = np.frombuffer(buffer, dtype=np.float64, count=3 * t, offset=8 * t * offset_rows)
        out = alias.reshape(3, t)
        assert out.base is not x.base
        with pytest.raises(ValueError, match="out overlaps x"):
            ica.robustica(x, out=out)
        with pytest.raises(ValueError, match="out overlaps x"):
            _core.robustica(x, out=out)
    # reversed strides: the span runs below the data pointer
    with pytest.raises(ValueError, match="out overlaps x"):
        ica.robustica(x[::-1, ::-1], out=np.frombuffer(buffer, np.float64, 3 * t).reshape(3, t))
    np.testing.assert_array_equal(x, before)
    # adjacent but disjoint memory is accepted
    wide = np.zeros((6, t))
    wide[:3] = x0
    ica.robustica(wide[:3], out=np.frombuffer(wide, np.float64, 3 * t, offset=24 * t).reshape(3, t))
    np.testing.assert_array_equal(wide[3:], ica.robustica(x0).sources)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="file ranges from /proc/self/maps")
def test_out_mapping_the_same_file_bytes_as_x_is_refused(tmp_path):
    # Two np.memmap of one file are two mappings at different addresses over the same file
    # bytes: only the file ranges show that writing the sources would change the data read.
    x0 = np.ascontiguousarray(make_mixture(2, 3, 3000).x)
    t = x0.shape[1]
    path = tmp_path / "record.bin"
    path.write_bytes(x0.tobytes() + bytes(8 * t * 4))
    x = np.memmap(path, dtype=np.float64, mode="r+", shape=(3, t))
    before = np.array(x)
    for offset_rows in (0, 1, 2):  # the same bytes, then partial overlaps
        out = np.memmap(path, dtype=np.float64, mode="r+", shape=(3, t), offset=8 * t * offset_rows)
        assert not np.may_share_memory(x, out)
        with pytest.raises(ValueError, match=r"out overlaps x: both map bytes .*record\.bin"):
            ica.robustica(x, out=out)
        del out
    # np.frombuffer of a second mmap.mmap of the same file
    with open(path, "r+b") as handle, mmap.mmap(handle.fileno(), 0) as mapping:
        out = np.frombuffer(mapping, dtype=np.float64, count=3 * t).reshape(3, t)
        with pytest.raises(ValueError, match="out overlaps x"):
            ica.robustica(x, out=out)
        del out
    np.testing.assert_array_equal(x, before)
    # the same file, disjoint bytes: accepted, and equal to the in-memory result
    out = np.memmap(path, dtype=np.float64, mode="r+", shape=(3, t), offset=8 * t * 3)
    result = ica.robustica(x, out=out)
    assert result.sources is out
    np.testing.assert_array_equal(np.asarray(out), ica.robustica(before).sources)
