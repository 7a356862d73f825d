"""effprof.StreamSeparator against the online ICA that real-time users pick today.

Run as a script::

    python benches/online_ica.py            # n = 3 and 8, JSON and text next to this file
    python benches/online_ica.py --quick    # n = 3 only, shorter record

Two plain NumPy implementations, written from the papers:

- EASI (Cardoso & Laheld, "Equivariant adaptive source separation", IEEE Trans. Signal
  Processing 44(12), 1996): the normalised serial update
  ``W <- W - mu [(y y^T - I) / (1 + mu y^T y) + (g y^T - y g^T) / (1 + mu |y^T g|)] W`` with the
  cubic nonlinearity ``g_i(y) = -sign(kurt_i) y^3`` (its stability condition holds for sub- and
  super-Gaussian sources alike when the sign follows each output's running kurtosis).
- ORICA (Hsu, Mullen, Jung & Cauwenberghs, "Real-time adaptive EEG source separation using
  online recursive independent component analysis", IEEE TNSRE 24(3), 2016): recursive
  least-squares whitening plus the recursive (fixed-point, natural-gradient) ICA rule with
  ``f = -2 tanh(y)`` (super-Gaussian) / ``2 tanh(y)`` (sub-Gaussian) chosen by the running
  kurtosis sign, a constant forgetting factor ``lambda`` (the tracking setting of ORICA) and
  symmetric orthogonalisation of the weights after each block, as in the authors' code.

EASI updates once per sample; ORICA on blocks of 8 samples (the block form of the authors'
code). Every method sees the same record (:func:`effprof.mixtures.abrupt_change`, the generator
the tests use too): independent sources (uniform, Laplace, phase-modulated sine, in turn), mixed
by ``A1`` for the first half and by an unrelated ``A2`` from then on. Reported per method and
setting:

- steady-state Amari index of ``W A1`` (mean over the last quarter of the first half);
- recovery, first dip: samples after the change until the Amari index of ``W A2`` is first back
  under 0.05;
- recovery, settled: samples after the change until the index is under 0.05 and stays under it
  at every check of the next ``SETTLE`` = 16 384 samples (a method whose steady state hovers at
  the threshold dips under it early by chance; this counts only a lasting recovery);
- the index's mean over the last quarter of the second half.

effprof runs at its defaults (``StreamSeparator(n)``), its ``separating`` matrix read after
every chunk of 256 samples.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

import effprof
from effprof.mixtures import abrupt_change, amari_index

BLOCK = 8
CHECK = 256
THRESHOLD = 0.05
#: "settled": below THRESHOLD at every check of the next SETTLE samples
SETTLE = 16_384


def easi(x: np.ndarray, mu: float):
    """Normalised EASI, one update per sample; yields the separating matrix every CHECK samples."""
    n, T = x.shape
    w = np.eye(n)
    m2 = np.ones(n)
    m4 = 3 * np.ones(n)
    eye = np.eye(n)
    beta = 1e-3
    for t in range(T):
        y = w @ x[:, t]
        y2 = y * y
        m2 += beta * (y2 - m2)
        m4 += beta * (y2 * y2 - m4)
        g = -np.sign(m4 / (m2 * m2) - 3.0) * y * y2
        yy = y @ y
        yg = y @ g
        h = (np.outer(y, y) - eye) / (1 + mu * yy) + (np.outer(g, y) - np.outer(y, g)) / (
            1 + mu * abs(yg)
        )
        w -= mu * h @ w
        if (t + 1) % CHECK == 0:
            yield w


def orica(x: np.ndarray, lam: float, cooling: bool = False):
    """ORICA with a constant forgetting factor ``lam`` (or, with ``cooling``, the authors' default
    schedule ``0.995 / t**0.6`` floored at ``lam``); yields the separating matrix every CHECK
    samples."""
    n, T = x.shape
    sphere = np.eye(n)
    weights = np.eye(n)
    m2 = np.ones(n)
    m4 = 3 * np.ones(n)
    beta = 1e-3
    lam_k = np.full(BLOCK, lam)
    floor = lam
    for t0 in range(0, T, BLOCK):
        block = x[:, t0 : t0 + BLOCK]
        npts = block.shape[1]
        if cooling:
            lam = max(0.995 / ((t0 + BLOCK) ** 0.6), floor)
            lam_k = np.full(BLOCK, lam)
        v = sphere @ block
        q = (1 - lam) / lam + np.trace(v.T @ v) / npts
        sphere = (sphere - v @ v.T / npts / q @ sphere) / (1 - lam)
        v = sphere @ block
        y = weights @ v
        y2 = y * y
        m2 += beta * (y2.mean(axis=1) - m2)
        m4 += beta * ((y2 * y2).mean(axis=1) - m4)
        super_gauss = m4 / (m2 * m2) > 3.0
        f = np.where(super_gauss[:, None], -2 * np.tanh(y), 2 * np.tanh(y))
        lk = lam_k[:npts]
        scale = np.prod(1 / (1 - lk))
        qk = 1 + lk * (np.einsum("ij,ij->j", f, y) - 1)
        weights = scale * (weights - y @ np.diag(lk / qk) @ f.T @ weights)
        d, e = np.linalg.eigh(weights @ weights.T)
        weights = e @ np.diag(1 / np.sqrt(d)) @ e.T @ weights
        if (t0 + BLOCK) % CHECK == 0:
            yield weights @ sphere


def effprof_stream(x: np.ndarray):
    sep = effprof.StreamSeparator(x.shape[0])
    for t0 in range(0, x.shape[1], CHECK):
        sep.push(x[:, t0 : t0 + CHECK])
        yield sep.separating if sep.ready else np.full((x.shape[0], x.shape[0]), np.nan)


def score(trace, a1: np.ndarray, a2: np.ndarray, half: int) -> dict:
    amari = []
    for w in trace:
        # the matrix after (i + 1) CHECK samples: the new mixing once it has seen one of its samples
        a = a1 if (len(amari) + 1) * CHECK <= half else a2
        amari.append(amari_index(w @ a) if np.isfinite(w).all() else np.nan)
    amari = np.asarray(amari)
    assert half % CHECK == 0
    per_half = half // CHECK
    q = per_half // 4
    steady = float(np.nanmean(amari[per_half - q : per_half]))
    after = amari[per_half:]
    below = np.flatnonzero(after < THRESHOLD)
    recovery = int((below[0] + 1) * CHECK) if below.size else None
    return {
        "steady_amari": steady,
        "recovery_samples": recovery,
        "settled_samples": settled(after),
        "after_change_amari": float(np.nanmean(after[-q:])),
        "first_below_samples": int((np.flatnonzero(amari < THRESHOLD)[0] + 1) * CHECK)
        if (amari < THRESHOLD).any()
        else None,
    }


def settled(after: np.ndarray) -> int | None:
    """Samples after the change until the index is below THRESHOLD at every check of the next
    SETTLE samples (the check that starts the stretch included); None if that never happens."""
    span = SETTLE // CHECK
    ok = np.isfinite(after) & (after < THRESHOLD)
    for i in range(after.size - span + 1):
        if ok[i : i + span].all():
            return int((i + 1) * CHECK)
    return None


def run(n: int, half: int, seed: int) -> list[dict]:
    x, _, a1, a2 = abrupt_change(n, half, seed)
    rows = []
    methods = [("effprof StreamSeparator (defaults)", lambda: effprof_stream(x))]
    for mu in (0.0005, 0.001, 0.002, 0.005):
        methods.append((f"EASI mu={mu}", lambda mu=mu: easi(x, mu)))
    methods.append(("ORICA cooling (0.995/t^0.6, floor 0.001)", lambda: orica(x, 0.001, True)))
    for lam in (0.0005, 0.001, 0.002, 0.005):
        methods.append((f"ORICA lambda={lam}", lambda lam=lam: orica(x, lam)))
    for name, make in methods:
        t0 = time.perf_counter()
        result = score(make(), a1, a2, half)
        result.update(method=name, n=n, seed=seed, seconds=time.perf_counter() - t0)
        rows.append(result)
        print(
            f"n={n} seed={seed} {name:36s} steady {result['steady_amari']:.4f}  first dip "
            f"{result['recovery_samples']}  settled {result['settled_samples']}  after "
            f"{result['after_change_amari']:.4f}  "
            f"({result['seconds']:.1f} s)",
            flush=True,
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--seeds", type=int, default=2)
    args = parser.parse_args()
    half = 240 * CHECK if args.quick else 600 * CHECK  # 61 440 or 153 600 samples
    sizes = (3,) if args.quick else (3, 8)
    rows = []
    for n in sizes:
        for seed in range(args.seeds):
            rows.extend(run(n, half, seed))
    here = Path(__file__).with_suffix("")
    summary = {
        "machine": platform.platform(),
        "half_samples": half,
        "threshold": THRESHOLD,
        "settle_samples": SETTLE,
        "rows": rows,
    }
    here.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    lines = [
        f"{'method':42s} {'n':>2s} {'seed':>4s} {'steady':>8s} {'first dip':>9s} "
        f"{'settled':>9s} {'after':>8s}"
    ]
    for r in rows:
        dip, ok = (
            "never" if r[key] is None else str(r[key])
            for key in ("recovery_samples", "settled_samples")
        )
        lines.append(
            f"{r['method']:42s} {r['n']:2d} {r['seed']:4d} {r['steady_amari']:8.4f} {dip:>9s} "
            f"{ok:>9s} {r['after_change_amari']:8.4f}"
        )
    here.with_suffix(".txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
