"""psd.roughness_of_stretches (the report's per-50 m roughness) equals psd.roughness per
stretch, bit for bit, errors included."""

from __future__ import annotations

import numpy as np
import pytest

from effprof import psd


def _noise_psd(n: np.ndarray) -> np.ndarray:
    return 1e-9 * np.asarray(n) ** -1.5


@pytest.mark.parametrize("with_noise", [False, True])
def test_stretches_equal_roughness_of_each(with_noise: bool) -> None:
    rng = np.random.default_rng(3)
    dx = 0.05
    # terrain-like (integrated) profiles: three of one length, one longer, one too short
    profiles = [np.cumsum(rng.standard_normal(m)) * 1e-3 for m in (1000, 1000, 1000, 1400, 20)]
    options = {
        "rms_band_cpm": (0.1, 4.0),
        "min_segments": 4,
        "passband_cpm": (0.1, 4.0),
        "noise_psd": _noise_psd if with_noise else None,
        "noise_rel_se": 0.1 if with_noise else 0.0,
    }
    batched = psd.roughness_of_stretches(profiles, dx, (0.1, 4.0), **options)
    assert len(batched) == len(profiles)
    for profile, got in zip(profiles, batched, strict=True):
        try:
            want = psd.roughness(profile, dx, (0.1, 4.0), **options)
        except ValueError as exc:
            assert isinstance(got, ValueError)
            assert str(got) == str(exc)
            continue
        assert isinstance(got, psd.Roughness)
        assert got.to_dict() == want.to_dict()
