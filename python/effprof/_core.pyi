"""Type stubs of the Rust extension ``effprof._core`` (see rust/python/).

Arrays are ``channels x samples``, float64 or complex128, any strides (read in place, no copy).
Errors: ``ValueError`` for bad values (non-finite data, singular covariance, bad options),
``TypeError`` for unsupported dtypes.
"""

from typing import Literal, TypedDict, TypeVar

import numpy as np
from numpy.typing import NDArray
from typing_extensions import Self, disjoint_base

__all__ = [
    "__version__",
    "whiten",
    "robustica",
    "clear_buffer_cache",
    "simd_path",
    "error_message",
    "StreamSeparator",
]

__version__: str

_Scalar = TypeVar("_Scalar", np.float64, np.complex128)

_WhiteningTuple = tuple[
    NDArray[_Scalar],  # mean (n,)
    NDArray[_Scalar],  # matrix M = Λ^{-1/2} U^H, (m, n)
    NDArray[_Scalar],  # dewhitening B = U Λ^{1/2}, (n, m)
    NDArray[np.float64],  # eigenvalues (n,), descending
]

class _RobustICADict(TypedDict):
    sources: NDArray[np.float64] | NDArray[np.complex128]  # (k, T)
    mixing: NDArray[np.float64] | NDArray[np.complex128]  # (n, k)
    n_iter: NDArray[np.int64]  # (k,)
    extracting: NDArray[np.float64] | NDArray[np.complex128]  # (dim, k)
    converged: NDArray[np.bool_]  # (k,)
    mean: NDArray[np.float64] | NDArray[np.complex128]  # (n,)
    whitening: (
        tuple[
            NDArray[np.float64] | NDArray[np.complex128],
            NDArray[np.float64] | NDArray[np.complex128],
            NDArray[np.float64] | NDArray[np.complex128],
            NDArray[np.float64],
        ]
        | None
    )
    data_power: float  # largest channel variance of x

def whiten(
    x: NDArray[_Scalar],
    n_components: int | None = None,
    rcond: float = 1e-10,
) -> tuple[NDArray[_Scalar], NDArray[_Scalar], NDArray[_Scalar], NDArray[np.float64]]:
    """Centre, covariance, PCA whitening: ``(mean, matrix, dewhitening, eigenvalues)``."""

def robustica(
    x: NDArray[np.float64] | NDArray[np.complex128],
    n_sources: int | None = None,
    kurtsign: NDArray[np.float64] | list[float] | None = None,
    tol: float = 1e-3,
    max_iter: int = 1000,
    prewhiten: bool = True,
    deflation: Literal["orthogonalization", "regression"] = "orthogonalization",
    dimred: bool = False,
    w_init: NDArray[np.float64] | NDArray[np.complex128] | None = None,
    stop_on_small_gradient: bool = False,
    rcond: float = 1e-10,
    mode: Literal["auto", "datapass", "moments"] = "auto",
    out: NDArray[np.float64] | NDArray[np.complex128] | None = None,
) -> _RobustICADict:
    """RobustICA (Zarzoso & Comon 2010) by deflation; docs/algorithm.md describes it.

    ``mode``: ``"datapass"`` (two fused passes over the samples per iteration), ``"moments"``
    (one pass accumulating the moment tensor, then iterations independent of ``T``; real data
    only) or ``"auto"`` (the tensor for real data with up to 24 channels).
    ``out``: a C-contiguous, writeable ``(k, T)`` array of the data's dtype, not overlapping ``x``
    (address ranges compared; two memory maps of one file are caught by ``effprof.robustica``
    on Linux, not here),
    to write the sources into (returned as ``sources``). Without it the sources get a new array
    whose memory is kept for reuse when the array is released (see ``clear_buffer_cache``).
    """

def clear_buffer_cache() -> int:
    """Release the idle output buffer kept for the next call; returns its size in bytes."""

def simd_path() -> Literal["avx512", "avx2+fma", "portable"]:
    """Instruction set the lane kernels chose at run time on this CPU."""

@disjoint_base
class StreamSeparator:
    """Online RobustICA over ``channels x samples`` chunks (rust/ica/stream.rs); the Python face,
    with ``dtype=np.float64`` in its signature, is ``effprof.StreamSeparator``."""

    def __new__(
        cls,
        n_channels: int,
        n_sources: int | None = None,
        *,
        kurtsign: list[float] | None = None,
        deflation: str = "orthogonalization",
        window: int | None = None,
        forgetting: float | None = None,
        update_every: int = 4096,
        tol: float = 0.001,
        max_iter: int = 200,
        dtype: object = None,
    ) -> Self: ...
    def push(
        self,
        chunk: NDArray[np.float64] | NDArray[np.float32],
        out: NDArray[np.float64] | NDArray[np.float32] | None = None,
    ) -> NDArray[np.float64] | NDArray[np.float32]:
        """Separate ``chunk``; returns the sources of exactly those samples.

        ``out``: a C-contiguous, writeable ``(n_sources, len)`` array of the chunk's dtype, not
        overlapping ``chunk`` (address ranges compared; two memory maps of one file are not
        detected: never pass such a pair).
        """
    def flush(self) -> NDArray[np.float64] | NDArray[np.float32]:
        """The sources held back: none, an empty ``(n_sources, 0)`` array."""
    def reset(self) -> None:
        """Forget everything seen."""
    @property
    def separating(self) -> NDArray[np.float64]: ...
    @property
    def mixing(self) -> NDArray[np.float64]: ...
    @property
    def mean(self) -> NDArray[np.float64]: ...
    @property
    def n_seen(self) -> int: ...
    @property
    def ready(self) -> bool: ...
    @property
    def n_channels(self) -> int: ...
    @property
    def n_sources(self) -> int: ...
    @property
    def update_every(self) -> int: ...
    @property
    def window(self) -> int | None: ...
    @property
    def forgetting(self) -> float | None: ...
    @property
    def dtype(self) -> np.dtype[np.floating]: ...
    @property
    def n_updates(self) -> int: ...
    @property
    def n_restarts(self) -> int: ...
    @property
    def last_error(self) -> str | None: ...
    def state_dict(self) -> dict[str, object]:
        """The whole state: numbers, strings and 1-D float64 arrays."""
    @classmethod
    def _from_state(cls, state: dict[str, object]) -> Self: ...

def error_message(kind: str, **fields: object) -> str:
    """The core's message for the error ``kind`` (e.g. ``"non_finite"``) with these fields.

    The one source of the error texts shared by the core, ``effprof.ica`` and
    ``effprof.reference`` (see rust/error.rs and rust/python/messages.rs).
    """
