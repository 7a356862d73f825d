"""Online RobustICA: :class:`StreamSeparator`, a thin Python face of the Rust stream state.

The state lives in the Rust core (``effprof._core.StreamSeparator``, rust/ica/stream.rs): the
running moment sums of the batch moment mode (every distinct monomial of degree <= 4 of the
pilot-whitened samples), merged exactly block by block. This module only adds the Python-side
signature (``dtype=np.float64``), pickling and ``from_state``; ``push`` is the core's own method
(no Python layer per chunk).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from effprof import _core

__all__ = ["StreamSeparator"]


def _dtype_name(dtype: Any) -> str:
    try:
        resolved = np.dtype(dtype)
    except TypeError as exc:
        raise TypeError(f"dtype must be np.float32 or np.float64, got {dtype!r}") from exc
    if resolved not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise TypeError(f"dtype must be np.float32 or np.float64, got {resolved}")
    return str(resolved.name)


class StreamSeparator(_core.StreamSeparator):
    """Online RobustICA: separate a multichannel stream chunk by chunk, in constant memory.

    Feed ``channels x samples`` chunks of any length (1 ... millions of samples, float32 or
    float64 as chosen by ``dtype``, any memory layout, read in place) to :meth:`push`; it returns
    the separated sources of exactly those samples (``n_sources x samples``). Internally the
    stream is cut into fixed blocks of ``update_every`` samples at absolute positions (never at
    chunk boundaries): each block's fourth-order moment sums are accumulated exactly, merged into
    the memory, and RobustICA (Zarzoso & Comon 2010, as :func:`effprof.robustica`) iterates on
    the memory's moment tensor, warm-started from the previous separation. The output therefore
    does not depend on how the stream was cut into chunks.

    Continuity: source ``k`` stays the same source across updates (new separating vectors are
    matched to the previous ones by assignment on their output correlations, then signs fixed),
    and the output crossfades linearly to a new separation over the first ``update_every // 4``
    samples after each update, so it has no steps.

    Before the first update (``update_every`` samples) the output is NaN and :attr:`ready` is
    False. A chunk with the wrong channel count, dtype or shape, or containing NaN/inf, raises
    (``ValueError``/``TypeError``) and leaves the state exactly as it was.

    Memory (at most one of ``window`` and ``forgetting``):

    - default: every sample since the start, restarted from the latest block when that block's
      outputs are correlated far beyond chance (an abrupt change of the mixing; a chi-square test
      on the off-diagonal output correlations). On stationary data this matches
      :func:`effprof.robustica` on the whole record.
    - ``window=N``: exactly the last ``N`` samples (a multiple of ``update_every``; an exact ring
      of block sums).
    - ``forgetting=lam``: sample weights ``lam ** age`` (a per-sample factor in (0, 1], applied
      block-wise: each block multiplies the earlier sums by ``lam ** update_every``); the memory is
      about ``1 / (1 - lam)`` samples. ``forgetting=1.0`` keeps every sample and never restarts.

    Args:
        n_channels: number of channels (rows of each chunk).
        n_sources: number of sources ``k`` (default ``n_channels``).
        kurtsign: per-source kurtosis sign (+1, -1 or 0), as in :func:`effprof.robustica`.
        deflation: ``"orthogonalization"`` or ``"regression"``.
        window, forgetting: the memory, see above.
        update_every: block length in samples: how often the separation is updated (at least
            ``max(16, 4 * n_channels)``).
        tol: termination tolerance of each update's iterations (scaled by ``1/sqrt(T)`` with ``T``
            the samples in memory, up to 2**24).
        max_iter: iteration limit per source and update.
        dtype: ``np.float64`` or ``np.float32``: the dtype of the chunks and of the output (the
            moments are always accumulated in float64).

    Attributes (read-only): ``separating`` (``k x n``, in effect for the next sample: sources =
    ``separating @ (x - mean)``), ``mixing`` (``n x k``, of the latest update), ``mean``,
    ``n_seen``, ``ready``, ``n_updates``, ``n_restarts``, ``last_error`` (why the latest update
    could not separate, e.g. a singular covariance), and the constructor's options.

    :meth:`state_dict` / :meth:`from_state` and pickling resume a stream in another process with
    bit-identical output.
    """

    def __new__(
        cls,
        n_channels: int,
        n_sources: int | None = None,
        *,
        kurtsign: Any = None,
        deflation: str = "orthogonalization",
        window: int | None = None,
        forgetting: float | None = None,
        update_every: int = 4096,
        tol: float = 1e-3,
        max_iter: int = 200,
        dtype: Any = np.float64,
    ) -> StreamSeparator:
        if kurtsign is not None:
            kurtsign = [float(v) for v in np.asarray(kurtsign, dtype=np.float64).ravel()]
        return super().__new__(
            cls,
            n_channels,
            n_sources,
            kurtsign=kurtsign,
            deflation=deflation,
            window=window,
            forgetting=forgetting,
            update_every=update_every,
            tol=tol,
            max_iter=max_iter,
            dtype=_dtype_name(dtype),
        )

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> StreamSeparator:
        """A separator resumed from :meth:`state_dict` output (bit-identical continuation)."""
        return cls._from_state(state)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return (type(self).from_state, (self.state_dict(),))

    def __repr__(self) -> str:
        memory = (
            f", window={self.window}"
            if self.window is not None
            else (f", forgetting={self.forgetting}" if self.forgetting is not None else "")
        )
        return (
            f"StreamSeparator({self.n_channels}, n_sources={self.n_sources}{memory}, "
            f"update_every={self.update_every}, dtype=np.{self.dtype.name}; "
            f"n_seen={self.n_seen}, ready={self.ready})"
        )
