"""A mid-size 4WD tractor on four tyres: bounce, pitch, roll and front-axle roll.

Degrees of freedom ``q = [z, θ, φ, α]``: vertical displacement of the body's centre of gravity
(up positive), body pitch (nose up positive), body roll (left side up positive) and the roll of
the front beam axle about its central longitudinal pivot (left wheel up positive). The pivot
sits on the body above the front axle line, so the axle's midpoint moves with the body there
and the axle rolls freely relative to the body; the rear wheels are rigid to the body. Each
tyre is a Kelvin–Voigt spring–damper to its own effective profile (the rear ones see the
front tracks a wheelbase later). Wheel centre heights are ``w = J q`` with

    front left  : z + a θ + (t/2) α        rear left  : z − b θ + (t/2) φ
    front right : z + a θ − (t/2) α        rear right : z − b θ − (t/2) φ

(a, b: CG behind the front axle / ahead of the rear axle; t: track width), so the axle
midpoint ``z + a θ`` is exactly the mean of the two front wheel centres.

The linear model (tyres always in contact) is solved by exact discretisation with a
first-order hold on the inputs and modal (diagonal) recursion via ``scipy.signal.lfilter``:
no Python loop over samples. Tyre lift-off is handled by ``solve_ivp`` on the nonlinear model
(only around the lift-off events; the linear solution is exact in between).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, cast

import numpy as np
from scipy import integrate, linalg, signal

__all__ = ["TractorParameters", "TractorModel", "VehicleResponse"]

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class TractorParameters:
    """Vehicle parameters in SI units; defaults describe a typical 60–90 kW 4WD tractor.

    ``body_mass_kg`` is everything but the front axle; ``front_mass_fraction`` is the share of
    the body's weight on the front axle, which places the body's centre of gravity
    ``(1 − f) · wheelbase`` behind the front axle. Key names follow the run-file [vehicle] table.
    """

    body_mass_kg: float = 4800.0
    front_axle_mass_kg: float = 500.0
    front_mass_fraction: float = 0.4
    wheelbase_m: float = 2.5
    track_width_m: float = 1.8
    body_pitch_inertia_kgm2: float = 7000.0
    body_roll_inertia_kgm2: float = 2000.0
    front_axle_roll_inertia_kgm2: float = 300.0
    front_tyre_stiffness_n_per_m: float = 300_000.0
    front_tyre_damping_ns_per_m: float = 2000.0
    rear_tyre_stiffness_n_per_m: float = 550_000.0
    rear_tyre_damping_ns_per_m: float = 3000.0
    front_tyre_radius_m: float = 0.6
    rear_tyre_radius_m: float = 0.8
    front_tyre_width_m: float = 0.38
    rear_tyre_width_m: float = 0.52

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"vehicle parameter {f.name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"vehicle parameter {f.name} must be positive and finite, got {value}"
                )
        if not 0.0 < self.front_mass_fraction < 1.0:
            raise ValueError(
                "front_mass_fraction must lie strictly between 0 and 1, "
                f"got {self.front_mass_fraction}"
            )

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TractorParameters:
        """Build from a mapping; unknown keys raise ValueError naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown vehicle parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**{k: float(v) for k, v in values.items()})

    def to_dict(self) -> dict[str, float]:
        """All parameters as floats (for the run file's [vehicle] table)."""
        return {k: float(v) for k, v in asdict(self).items()}

    def with_changes(self, **changes: float) -> TractorParameters:
        """A copy with some parameters changed."""
        return replace(self, **changes)

    @property
    def total_mass_kg(self) -> float:
        """Body plus front axle."""
        return self.body_mass_kg + self.front_axle_mass_kg

    @property
    def cg_behind_front_axle_m(self) -> float:
        """Distance a from the front axle back to the body's centre of gravity."""
        return (1.0 - self.front_mass_fraction) * self.wheelbase_m

    @property
    def cg_ahead_of_rear_axle_m(self) -> float:
        """Distance b from the body's centre of gravity back to the rear axle."""
        return self.front_mass_fraction * self.wheelbase_m

    @property
    def static_wheel_loads_n(self) -> np.ndarray:
        """Static vertical loads on the FL, FR, RL, RR tyres (N)."""
        front = (self.front_mass_fraction * self.body_mass_kg + self.front_axle_mass_kg) / 2
        rear = (1.0 - self.front_mass_fraction) * self.body_mass_kg / 2
        return GRAVITY_MPS2 * np.array([front, front, rear, rear])

    @property
    def tyre_stiffness(self) -> np.ndarray:
        """FL, FR, RL, RR vertical stiffness (N/m)."""
        kf, kr = self.front_tyre_stiffness_n_per_m, self.rear_tyre_stiffness_n_per_m
        return np.array([kf, kf, kr, kr])

    @property
    def tyre_damping(self) -> np.ndarray:
        """FL, FR, RL, RR vertical damping (N·s/m)."""
        cf, cr = self.front_tyre_damping_ns_per_m, self.rear_tyre_damping_ns_per_m
        return np.array([cf, cf, cr, cr])

    @property
    def static_tyre_deflections_m(self) -> np.ndarray:
        """Static deflection of each tyre: weight share / stiffness (FL, FR, RL, RR)."""
        return cast("np.ndarray", self.static_wheel_loads_n / self.tyre_stiffness)


@dataclass
class VehicleResponse:
    """Solution at the sample times: DOFs, sensor accelerations and tyre forces."""

    q: np.ndarray  # (4, T) z, θ, φ, α (m, rad), about static equilibrium
    q_dot: np.ndarray  # (4, T)
    q_ddot: np.ndarray  # (4, T)
    sensor_acceleration: np.ndarray  # (3, T) left wheel centre, right wheel centre, axle midpoint
    tyre_force_n: (
        np.ndarray
    )  # (4, T) total (static + dynamic) vertical tyre force, >= 0 if in contact
    contact_lost: bool
    method: str


class TractorModel:
    """Matrices of the 4-DOF model and its solvers."""

    #: sensor rows: left wheel centre, right wheel centre, axle midpoint
    SENSOR_NAMES = ("left", "right", "axle")

    def __init__(self, params: TractorParameters | None = None) -> None:
        p = params if params is not None else TractorParameters()
        if not isinstance(p, TractorParameters):
            raise TypeError(f"params must be TractorParameters, got {type(p).__name__}")
        self.params = p
        a, b = p.cg_behind_front_axle_m, p.cg_ahead_of_rear_axle_m
        half_track = p.track_width_m / 2
        self.J = np.array(
            [
                [1.0, a, 0.0, half_track],
                [1.0, a, 0.0, -half_track],
                [1.0, -b, half_track, 0.0],
                [1.0, -b, -half_track, 0.0],
            ]
        )
        self.J_sensor = np.array(
            [
                [1.0, a, 0.0, half_track],
                [1.0, a, 0.0, -half_track],
                [1.0, a, 0.0, 0.0],
            ]
        )
        m_axle = p.front_axle_mass_kg
        self.M = np.array(
            [
                [p.body_mass_kg + m_axle, m_axle * a, 0.0, 0.0],
                [m_axle * a, p.body_pitch_inertia_kgm2 + m_axle * a * a, 0.0, 0.0],
                [0.0, 0.0, p.body_roll_inertia_kgm2, 0.0],
                [0.0, 0.0, 0.0, p.front_axle_roll_inertia_kgm2],
            ]
        )
        self.k = p.tyre_stiffness
        self.c = p.tyre_damping
        self.K = self.J.T @ np.diag(self.k) @ self.J
        self.C = self.J.T @ np.diag(self.c) @ self.J
        self.M_inv = np.linalg.inv(self.M)
        # state x = [q, q̇]; input u = [r (4), ṙ (4)] tyre-ground heights and their rates
        zeros = np.zeros((4, 4))
        self.A = np.block([[zeros, np.eye(4)], [-self.M_inv @ self.K, -self.M_inv @ self.C]])
        self.B = np.block(
            [
                [np.zeros((4, 8))],
                [self.M_inv @ self.J.T @ np.diag(self.k), self.M_inv @ self.J.T @ np.diag(self.c)],
            ]
        )

    # ------------------------------------------------------------------ modal properties
    def undamped_frequencies_hz(self) -> np.ndarray:
        """Natural frequencies of the undamped model (sorted, Hz)."""
        eig = linalg.eigvalsh(self.K, self.M)
        return np.sort(np.sqrt(np.maximum(eig, 0.0)) / (2 * np.pi))

    def modes(self) -> list[dict[str, Any]]:
        """Damped modes from the state matrix: frequency (Hz), damping ratio and dominant DOF."""
        eigvals, eigvecs = np.linalg.eig(self.A)
        out = []
        names = ("bounce", "pitch", "body roll", "axle roll")
        scale = np.array([1.0, 1.0, self.params.track_width_m / 2, self.params.track_width_m / 2])
        scale[1] = self.params.wheelbase_m / 2
        for lam, vec in zip(eigvals, eigvecs.T, strict=True):
            if lam.imag <= 0:
                continue
            shape = np.abs(vec[:4]) * scale
            out.append(
                {
                    "frequency_hz": abs(lam) / (2 * np.pi),
                    "damped_frequency_hz": lam.imag / (2 * np.pi),
                    "damping_ratio": -lam.real / abs(lam),
                    "dominant_dof": names[int(np.argmax(shape))],
                }
            )
        return sorted(out, key=lambda m: m["frequency_hz"])

    def static_equilibrium(self, r0: np.ndarray) -> np.ndarray:
        """Displacements q (about the flat-ground equilibrium) for constant tyre inputs r0 (4,)."""
        return np.linalg.solve(self.K, self.J.T @ (self.k * r0))

    # ------------------------------------------------------------------ linear solution
    def _discretise(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Φ and the input matrices of u[k] and u[k+1] (first-order hold), from one expm."""
        n, m = self.A.shape[0], self.B.shape[1]
        block = np.zeros((n + 2 * m, n + 2 * m))
        block[:n, :n] = self.A
        block[:n, n : n + m] = self.B
        block[n : n + m, n + m :] = np.eye(m) / dt
        e = linalg.expm(block * dt)
        phi = e[:n, :n]
        gamma_hold = e[:n, n : n + m]
        gamma_ramp = e[:n, n + m :]
        return phi, gamma_hold - gamma_ramp, gamma_ramp

    @staticmethod
    def _propagate(
        phi: np.ndarray, g0: np.ndarray, g1: np.ndarray, u: np.ndarray, x0: np.ndarray
    ) -> np.ndarray:
        """States (8, T) of x[k+1] = Φ x[k] + G0 u[k] + G1 u[k+1], x[0] = x0, in modal form."""
        eigvals, vecs = np.linalg.eig(phi)
        vecs_inv = np.linalg.inv(vecs)
        # a real state is the sum over a conjugate pair: run one of each pair and double it
        keep = [j for j, lam in enumerate(eigvals) if lam.imag > 0 or abs(lam.imag) < 1e-14]
        weight = np.array([2.0 if eigvals[j].imag > 0 else 1.0 for j in keep])
        # modal forcing (m, T-1) with real BLAS products: stack real and imaginary parts
        m0 = vecs_inv[keep] @ g0
        m1 = vecs_inv[keep] @ g1
        n_keep = len(keep)
        stacked = (
            np.vstack([m0.real, m0.imag]) @ u[:, :-1] + np.vstack([m1.real, m1.imag]) @ u[:, 1:]
        )
        forcing = stacked[:n_keep] + 1j * stacked[n_keep:]
        xi0 = vecs_inv[keep] @ x0
        modal = np.empty((n_keep, u.shape[1]), dtype=complex)
        for i, j in enumerate(keep):
            lam = eigvals[j]
            # ξ[k+1] = λ ξ[k] + f[k], ξ[0] = ξ0
            modal[i, 0] = xi0[i]
            modal[i, 1:], _ = signal.lfilter([1.0], [1.0, -lam], forcing[i], zi=[lam * xi0[i]])
        shapes = vecs[:, keep] * weight
        return cast("np.ndarray", shapes.real @ modal.real - shapes.imag @ modal.imag)

    def simulate_linear(
        self, r: np.ndarray, r_dot: np.ndarray, fs_hz: float, *, x0: np.ndarray | None = None
    ) -> VehicleResponse:
        """Response to tyre inputs r (4, T) [m] and ṙ (4, T) [m/s] sampled at ``fs_hz``.

        Starts at state ``x0`` = [q, q̇] (default: the static equilibrium for the first input
        sample). Exact for inputs linear
        between samples; each mode is a first-order complex recursion run by ``lfilter``.
        """
        r, r_dot = self._check_inputs(r, r_dot)
        phi, g0, g1 = self._discretise(1.0 / float(fs_hz))
        if x0 is None:
            x0 = np.concatenate([self.static_equilibrium(r[:, 0]), np.zeros(4)])
        states = self._propagate(phi, g0, g1, np.vstack([r, r_dot]), x0)
        return self._response(states[:4], states[4:], r, r_dot, method="linear")

    # ------------------------------------------------------------------ nonlinear solution
    def simulate_contact_loss(
        self,
        r: np.ndarray,
        r_dot: np.ndarray,
        fs_hz: float,
        *,
        rtol: float = 1e-6,
        hybrid: bool = True,
        chunk_s: float = 0.5,
        settle_s: float = 0.05,
    ) -> VehicleResponse:
        """Like :meth:`simulate_linear` but tyres cannot pull: force = max(0, static + k δ + c δ̇).

        The nonlinear model is integrated by ``solve_ivp`` (RK45, inputs linear between
        samples). With ``hybrid`` (default) only the stretches around lift-off are integrated
        that way: the exact linear solution runs until a tyre force would turn negative, the
        nonlinear integration takes over from the sample before, in chunks of ``chunk_s``,
        until all tyres have been in contact for ``settle_s``; then the linear solution
        continues from that state. Where all tyres touch, both models are the same equations.
        """
        r, r_dot = self._check_inputs(r, r_dot)
        dt = 1.0 / float(fs_hz)
        n_samples = r.shape[1]
        t = dt * np.arange(n_samples)
        static = self.params.static_wheel_loads_n
        jt = self.J.T

        def rhs(time: float, x: np.ndarray) -> np.ndarray:
            pos = min(max(time / dt, 0.0), n_samples - 1.0)
            i = min(int(pos), n_samples - 2)
            frac = pos - i
            ri = r[:, i] + frac * (r[:, i + 1] - r[:, i])
            rdi = r_dot[:, i] + frac * (r_dot[:, i + 1] - r_dot[:, i])
            spring = self.k * (ri - self.J @ x[:4]) + self.c * (rdi - self.J @ x[4:])
            force = np.maximum(static + spring, 0.0)
            # gravity balances the static loads at the flat-ground equilibrium
            return np.concatenate([x[4:], self.M_inv @ (jt @ (force - static))])

        def integrate_span(a: int, b: int, x_start: np.ndarray) -> np.ndarray:
            sol = integrate.solve_ivp(
                rhs,
                (t[a], t[b]),
                x_start,
                t_eval=t[a : b + 1],
                rtol=rtol,
                atol=1e-9,
                max_step=10 * dt,
            )
            if not sol.success:
                raise RuntimeError(f"contact-loss integration failed: {sol.message}")
            return cast("np.ndarray", sol.y)

        def forces(states: np.ndarray, a: int, b: int) -> np.ndarray:
            q, qd = states[:4], states[4:]
            return cast(
                "np.ndarray",
                static[:, None]
                + self.k[:, None] * (r[:, a:b] - self.J @ q)
                + self.c[:, None] * (r_dot[:, a:b] - self.J @ qd),
            )

        x0 = np.concatenate([self.static_equilibrium(r[:, 0]), np.zeros(4)])
        if not hybrid:
            states = integrate_span(0, n_samples - 1, x0)
            return self._response(states[:4], states[4:], r, r_dot, method="contact-loss")

        phi, g0, g1 = self._discretise(dt)
        u = np.vstack([r, r_dot])
        states = np.empty((8, n_samples))
        chunk = max(2, int(round(chunk_s * fs_hz)))
        settle = max(1, int(round(settle_s * fs_hz)))
        k, x = 0, x0
        while k < n_samples - 1:
            states[:, k:] = self._propagate(phi, g0, g1, u[:, k:], x)
            negative = np.flatnonzero(np.any(forces(states[:, k:], k, n_samples) < 0, axis=0))
            if negative.size == 0:
                break
            s = k + max(int(negative[0]) - 1, 0)
            x = states[:, s]
            while True:
                e = min(s + chunk, n_samples - 1)
                states[:, s : e + 1] = integrate_span(s, e, x)
                x = states[:, e]
                tail = forces(states[:, max(s, e - settle) : e + 1], max(s, e - settle), e + 1)
                if e == n_samples - 1 or np.all(tail > 0):
                    k = e
                    break
                s = e
        return self._response(states[:4], states[4:], r, r_dot, method="contact-loss")

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _check_inputs(r: np.ndarray, r_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = np.asarray(r, dtype=float)
        r_dot = np.asarray(r_dot, dtype=float)
        if r.ndim != 2 or r.shape[0] != 4 or r.shape != r_dot.shape or r.shape[1] < 2:
            raise ValueError("tyre inputs r and r_dot must both have shape (4, T) with T >= 2")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(r_dot))):
            raise ValueError("tyre inputs contain NaN or inf")
        return r, r_dot

    def _response(
        self, q: np.ndarray, q_dot: np.ndarray, r: np.ndarray, r_dot: np.ndarray, method: str
    ) -> VehicleResponse:
        static = self.params.static_wheel_loads_n[:, None]
        force = (
            static + self.k[:, None] * (r - self.J @ q) + self.c[:, None] * (r_dot - self.J @ q_dot)
        )
        contact_lost = bool(np.any(force < 0))
        if method == "contact-loss":
            force = np.maximum(force, 0.0)
        q_ddot = self.M_inv @ (self.J.T @ (force - static))
        return VehicleResponse(
            q=q,
            q_dot=q_dot,
            q_ddot=q_ddot,
            sensor_acceleration=self.J_sensor @ q_ddot,
            tyre_force_n=force,
            contact_lost=contact_lost,
            method=method,
        )
