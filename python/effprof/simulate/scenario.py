"""One simulated measurement run: terrain → tyres → tractor → sensors."""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from scipy import integrate, signal

from effprof.simulate.measured import as_measured_terrain
from effprof.simulate.presets import Preset, get_preset, get_vehicle
from effprof.simulate.terrain import (
    TerrainProfiles,
    TerrainSpec,
    roughness_summary,
    synthesize_terrain,
)
from effprof.simulate.tractor import TractorModel, TractorParameters
from effprof.simulate.tyre import (
    PatchAverageSoil,
    SoilParameters,
    TyreParameters,
    effective_profile,
    rigid_disc_envelope,
)

__all__ = ["SimulatedRun", "simulate_run", "COLUMN_UNITS"]

#: data columns of a simulated run and their units
COLUMN_UNITS = {
    "t": "s",
    "acc_left": "m/s2",
    "acc_right": "m/s2",
    "acc_axle": "m/s2",
    "v": "m/s",
    "prof_left": "m",
    "prof_right": "m",
    "eff_left": "m",
    "eff_right": "m",
    "orig_left": "m",
    "orig_right": "m",
}

_CONTACT_MODES = ("auto", "linear", "always")


@dataclass
class SimulatedRun:
    """Everything a simulated run produced; arrays are sampled at the DAQ times ``time_s``.

    Accelerations are dynamic vertical accelerations (gravity removed) in m/s²; profiles are in
    metres: ``prof_*`` the profiler's measurement of the original profile, ``eff_*`` the true
    effective profiles under the front tyres, ``orig_*`` the original profiles, all at the
    front axle's position ``distance_m``.
    """

    name: str
    preset: str
    seed: Any
    fs_hz: float
    time_s: np.ndarray
    speed_mps: np.ndarray
    distance_m: np.ndarray
    acc_left: np.ndarray
    acc_right: np.ndarray
    acc_axle: np.ndarray
    prof_left: np.ndarray
    prof_right: np.ndarray
    eff_left: np.ndarray
    eff_right: np.ndarray
    orig_left: np.ndarray
    orig_right: np.ndarray
    speed_kmh: float
    speed_varies: bool
    vehicle: TractorParameters
    terrain: TerrainProfiles
    effective_front_grid: np.ndarray  # (2, N) on terrain.x_m
    effective_rear_grid: np.ndarray  # (2, N) on terrain.x_m
    soil: SoilParameters | PatchAverageSoil
    contact_lost: bool
    solver: str
    options: dict[str, Any] = field(default_factory=dict)
    tyre_info: dict[str, dict[str, float]] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """Number of DAQ samples."""
        return int(self.time_s.size)

    @property
    def duration_s(self) -> float:
        """Time between the first and the last sample."""
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def length_m(self) -> float:
        """Distance travelled by the front axle."""
        return float(self.distance_m[-1] - self.distance_m[0])

    def columns(self) -> dict[str, np.ndarray]:
        """Data columns in file order (``v`` only when the speed varies)."""
        cols = {
            "t": self.time_s,
            "acc_left": self.acc_left,
            "acc_right": self.acc_right,
            "acc_axle": self.acc_axle,
        }
        if self.speed_varies:
            cols["v"] = self.speed_mps
        cols.update(
            prof_left=self.prof_left,
            prof_right=self.prof_right,
            eff_left=self.eff_left,
            eff_right=self.eff_right,
            orig_left=self.orig_left,
            orig_right=self.orig_right,
        )
        return cols

    def units(self) -> dict[str, str]:
        """Unit of every column in :meth:`columns`."""
        return {name: COLUMN_UNITS[name] for name in self.columns()}

    def profile_statistics(self, band_cpm: tuple[float, float] = (0.05, 2.0)) -> dict[str, Any]:
        """RMS, C, W of the original and effective front-track profiles over the driven stretch.

        Computed on the terrain grid between the first and last front-axle positions.
        """
        x = self.terrain.x_m
        sel = (x >= self.distance_m[0]) & (x <= self.distance_m[-1])
        out: dict[str, Any] = {}
        for i, track in enumerate(("left", "right")):
            out[f"original_{track}"] = roughness_summary(
                self.terrain.tracks[i, sel], self.terrain.dx_m, band_cpm
            )
            out[f"effective_{track}"] = roughness_summary(
                self.effective_front_grid[i, sel], self.terrain.dx_m, band_cpm
            )
        return out


def _seed_streams(seed: Any, n: int) -> list[np.random.Generator]:
    if isinstance(seed, np.random.SeedSequence):
        sequence = seed
    else:
        try:
            sequence = np.random.SeedSequence(seed)
        except TypeError as exc:
            raise TypeError(f"seed must be an int (or None / SeedSequence), got {seed!r}") from exc
    return [np.random.default_rng(s) for s in sequence.spawn(n)]


def _smooth_unit_process(
    rng: np.random.Generator, n: int, fs_hz: float, corner_hz: float
) -> np.ndarray:
    """Zero-mean, unit-variance random process low-passed at ``corner_hz`` (zero phase)."""
    white = rng.standard_normal(n)
    sos = signal.butter(2, corner_hz, fs=fs_hz, output="sos")
    pad = min(n - 1, int(3 * fs_hz / corner_hz))
    smooth = signal.sosfiltfilt(sos, white, padlen=pad)
    std = smooth.std()
    return cast("np.ndarray", smooth / std if std > 0 else smooth)


def _speed_profile(
    rng: np.random.Generator,
    speed_mps: float,
    variation: float,
    corner_hz: float,
    length_m: float,
    fs_hz: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Speed (m/s) and distance (m) at the DAQ times until the front axle has covered length_m."""
    if variation == 0.0:
        n = int(math.floor(length_m / speed_mps * fs_hz)) + 1
        t = np.arange(n) / fs_hz
        return np.full(n, speed_mps), speed_mps * t
    # simulate the smooth speed process at 10 Hz, then interpolate to the DAQ rate; lengthen
    # the record until the front axle has covered the distance
    coarse_fs = 10.0
    duration = 1.2 * length_m / speed_mps + 10.0
    for _ in range(8):
        n_coarse = int(duration * coarse_fs) + 2
        u = _smooth_unit_process(rng, n_coarse, coarse_fs, corner_hz)
        v_coarse = speed_mps * np.maximum(1.0 + variation * u, 0.2)
        t_coarse = np.arange(n_coarse) / coarse_fs
        if integrate.trapezoid(v_coarse, t_coarse) > length_m:
            break
        duration *= 2.0
    t = np.arange(int(t_coarse[-1] * fs_hz)) / fs_hz
    v = np.interp(t, t_coarse, v_coarse)
    x = integrate.cumulative_trapezoid(v, t, initial=0.0)
    n = int(np.searchsorted(x, length_m, side="right"))
    n = min(max(n, 2), x.size)
    return v[:n], x[:n]


def _check_number(value: Any, what: str, lo: float, hi: float, *, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{what} must be a number, got {value!r}")
    value = float(value)
    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        raise ValueError(f"{what} must lie in {'(' if lo_open else '['}{lo}, {hi}], got {value}")
    return cast("float", value)


def simulate_run(
    preset: str | Preset = "hard_field_road",
    *,
    speed_kmh: float = 3.58,
    length_m: float | None = None,
    seed: Any = 0,
    fs_hz: float = 1000.0,
    vehicle: TractorParameters | str | None = None,
    terrain: Any = None,
    soil: SoilParameters | PatchAverageSoil | None = None,
    dx_m: float = 0.01,
    speed_variation: float = 0.0,
    speed_corner_hz: float = 0.05,
    engine_firing_hz: float = 70.0,
    engine_amplitude_mps2: float = 0.3,
    engine_harmonics: tuple[float, ...] = (1.0, 0.4, 0.2),
    engine_sensor_gains: tuple[float, float, float] = (0.6, 0.7, 1.0),
    sensor_noise_mps2: float = 0.02,
    profiler_radius_m: float = 0.1,
    profiler_noise_m: float = 0.3e-3,
    contact: str = "auto",
    name: str | None = None,
) -> SimulatedRun:
    """Simulate one run of the tractor over a preset terrain.

    ``preset`` names an entry of :data:`effprof.simulate.PRESETS` (terrain spectrum + soil);
    ``terrain``/``soil`` override its parts. ``terrain`` may also be a *measured* profile: a
    :class:`~effprof.simulate.measured.MeasuredTerrain`, an array (N, 2|3) of distance,
    height[, height_right] in metres, or a CSV/NPZ file of those
    (:func:`~effprof.simulate.measured.load_measured_terrain`; one track drives both wheels).
    The tractor then starts a wheelbase plus a margin into the profile and ``length_m``
    defaults to as far as the profile reaches. ``vehicle``: parameters or a family name of
    :data:`~effprof.simulate.presets.VEHICLES`. The front axle drives ``length_m`` metres
    (default 200 on synthetic terrain) from x = 0 at ``speed_kmh`` (constant, or varying by
    ``speed_variation`` relative RMS with a smooth random process whose corner is
    ``speed_corner_hz``; then a speed column is written).
    Engine noise: firing harmonics at multiples of ``engine_firing_hz`` (±1 % slow rpm
    wander), fundamental amplitude ``engine_amplitude_mps2`` at the axle midpoint, scaled per
    sensor by ``engine_sensor_gains`` (left, right, midpoint: the pivot bracket sits on the
    engine, so the midpoint sees the most). ``sensor_noise_mps2`` is white noise RMS per
    accelerometer. The profiler is a rigid wheel of ``profiler_radius_m`` on the original
    profile with white noise ``profiler_noise_m``. ``contact``: ``"auto"`` (linear, re-solved
    with tyre lift-off if a tyre force would turn negative), ``"linear"`` (never; warns),
    ``"always"`` (always the nonlinear solver; slow).
    """
    timings: dict[str, float] = {}
    start = time.perf_counter()
    chosen = get_preset(preset)
    measured = as_measured_terrain(terrain)
    spec = terrain if terrain is not None else chosen.terrain
    ground = soil if soil is not None else chosen.soil
    if measured is None and not isinstance(spec, TerrainSpec):
        raise TypeError(
            "terrain must be a TerrainSpec, a MeasuredTerrain, an array of distance/height or "
            f"a CSV/NPZ path, got {type(spec).__name__}"
        )
    if not isinstance(ground, (SoilParameters, PatchAverageSoil)):
        raise TypeError(
            f"soil must be SoilParameters or PatchAverageSoil, got {type(ground).__name__}"
        )
    params = get_vehicle(vehicle) if vehicle is not None else TractorParameters()
    speed_kmh = _check_number(speed_kmh, "speed_kmh", 0.5, 40.0)
    margin = 2.0 + max(params.front_tyre_radius_m, params.rear_tyre_radius_m)
    dx_m = _check_number(dx_m, "dx_m", 0.0, 0.05, lo_open=True)
    measured_grid = None
    if measured is not None:
        grid_x, grid_tracks = measured.on_grid(dx_m)
        start = grid_x[0] + params.wheelbase_m + margin
        available = float(grid_x[-1] - start - margin)
        if available < 5.0:
            raise ValueError(
                f"the measured profile ({measured.length_m:.1f} m) is too short: the run starts "
                f"{params.wheelbase_m + margin:.1f} m in (wheelbase + margin) and needs that "
                "margin at the end too, leaving less than 5 m to drive"
            )
        if length_m is None:
            length_m = available
        elif _check_number(length_m, "length_m", 5.0, 1e5) > available:
            raise ValueError(
                f"length_m = {length_m:g} m exceeds what the measured profile allows "
                f"({available:.1f} m of its {measured.length_m:.1f} m: the run starts a "
                "wheelbase plus a margin in); pass length_m=None or a shorter length"
            )
        measured_grid = (grid_x - start, grid_tracks)
    elif length_m is None:
        length_m = 200.0
    length_m = _check_number(length_m, "length_m", 5.0, 1e5)
    fs_hz = _check_number(fs_hz, "fs_hz", 50.0, 1e5)
    speed_variation = _check_number(speed_variation, "speed_variation", 0.0, 0.5)
    speed_corner_hz = _check_number(speed_corner_hz, "speed_corner_hz", 0.0, 1.0, lo_open=True)
    engine_firing_hz = _check_number(engine_firing_hz, "engine_firing_hz", 1.0, 0.45 * fs_hz)
    engine_amplitude_mps2 = _check_number(
        engine_amplitude_mps2, "engine_amplitude_mps2", 0.0, 100.0
    )
    sensor_noise_mps2 = _check_number(sensor_noise_mps2, "sensor_noise_mps2", 0.0, 100.0)
    profiler_radius_m = _check_number(
        profiler_radius_m, "profiler_radius_m", 0.0, 1.0, lo_open=True
    )
    profiler_noise_m = _check_number(profiler_noise_m, "profiler_noise_m", 0.0, 0.1)
    harmonics = tuple(_check_number(h, "engine_harmonics", 0.0, 10.0) for h in engine_harmonics)
    if len(engine_sensor_gains) != 3:
        raise ValueError("engine_sensor_gains must give (left, right, midpoint) gains")
    gains = np.array(
        [_check_number(g, "engine_sensor_gains", -10.0, 10.0) for g in engine_sensor_gains]
    )
    if contact not in _CONTACT_MODES:
        raise ValueError(f"contact must be one of {_CONTACT_MODES}, got {contact!r}")
    if measured is None and params.track_width_m != spec.track_width_m:
        # the terrain's coherence is defined for the vehicle's track width
        spec = spec.with_changes(track_width_m=params.track_width_m)
    terrain_rng, speed_rng, engine_rng, noise_rng = _seed_streams(seed, 4)
    speed_mps = speed_kmh / 3.6

    # --- speed and positions at the DAQ times
    speed, distance = _speed_profile(
        speed_rng, speed_mps, speed_variation, speed_corner_hz, length_m, fs_hz
    )
    n_samples = speed.size
    if n_samples < 16:
        raise ValueError("run too short: fewer than 16 samples; raise length_m or fs_hz")
    time_s = np.arange(n_samples) / fs_hz

    # --- terrain, with margins for the rear axle (a wheelbase behind) and the tyre windows
    if measured_grid is not None:
        grid_x, grid_tracks = measured_grid
        profiles = TerrainProfiles(
            x_m=grid_x,
            left_m=grid_tracks[0],
            right_m=grid_tracks[1],
            dx_m=dx_m,
            spec=measured,
            seed=None,
            meta={"n_points": int(grid_x.size), "measured": True},
        )
    else:
        x_start = -params.wheelbase_m - margin
        ground_length = distance[-1] + params.wheelbase_m + 2 * margin
        profiles = synthesize_terrain(
            spec, ground_length, dx_m=dx_m, x_start_m=x_start, seed=terrain_rng
        )
    timings["terrain"] = time.perf_counter() - start

    # --- tyre/soil interaction: effective profiles under front and rear tyres
    loads = params.static_wheel_loads_n
    front_tyre = TyreParameters(
        params.front_tyre_radius_m,
        params.front_tyre_width_m,
        loads[0],
        params.front_tyre_stiffness_n_per_m,
    )
    rear_tyre = TyreParameters(
        params.rear_tyre_radius_m,
        params.rear_tyre_width_m,
        loads[2],
        params.rear_tyre_stiffness_n_per_m,
    )
    original = profiles.tracks
    eff_front, front_info = effective_profile(original, dx_m, front_tyre, ground, return_info=True)
    eff_rear, rear_info = effective_profile(original, dx_m, rear_tyre, ground, return_info=True)
    profiler_grid = rigid_disc_envelope(original, dx_m, profiler_radius_m)
    timings["tyres"] = time.perf_counter() - start - timings["terrain"]

    # --- tyre inputs at the DAQ times: heights and their rates dz/dx · v
    grid = profiles.x_m

    def at(values: np.ndarray, x: np.ndarray) -> np.ndarray:
        return np.vstack([np.interp(x, grid, row) for row in values])

    x_rear = distance - params.wheelbase_m
    slope_front = np.gradient(eff_front, dx_m, axis=1)
    slope_rear = np.gradient(eff_rear, dx_m, axis=1)
    r = np.vstack([at(eff_front, distance), at(eff_rear, x_rear)])
    r_dot = np.vstack([at(slope_front, distance), at(slope_rear, x_rear)]) * speed

    t0 = time.perf_counter()
    model = TractorModel(params)
    if contact == "always":
        response = model.simulate_contact_loss(r, r_dot, fs_hz)
    else:
        response = model.simulate_linear(r, r_dot, fs_hz)
        if response.contact_lost and contact == "auto":
            response = model.simulate_contact_loss(r, r_dot, fs_hz)
        elif response.contact_lost:
            warnings.warn(
                "a tyre force turned negative (the tyre would lift off) but contact='linear' "
                "keeps the linear model; use contact='auto' for the lift-off solver",
                RuntimeWarning,
                stacklevel=2,
            )
    timings["vehicle"] = time.perf_counter() - t0

    # --- engine harmonics and sensor noise
    rpm_wander = _smooth_unit_process(engine_rng, n_samples, fs_hz, 0.2) if n_samples > 64 else 0.0
    firing = engine_firing_hz * (1.0 + 0.01 * rpm_wander)
    phase = 2 * np.pi * integrate.cumulative_trapezoid(firing, time_s, initial=0.0)
    engine = np.zeros(n_samples)
    for order, rel in enumerate(harmonics, start=1):
        if rel > 0 and order * engine_firing_hz < 0.5 * fs_hz:
            engine += rel * np.sin(order * phase + engine_rng.uniform(0, 2 * np.pi))
    engine *= engine_amplitude_mps2
    acc = response.sensor_acceleration + gains[:, None] * engine[None, :]
    acc = acc + sensor_noise_mps2 * noise_rng.standard_normal(acc.shape)
    prof = at(profiler_grid, distance) + profiler_noise_m * noise_rng.standard_normal(
        (2, n_samples)
    )
    orig = at(original, distance)
    timings["total"] = time.perf_counter() - start

    options = {
        "length_m": float(distance[-1]),
        "dx_m": dx_m,
        "speed_variation": speed_variation,
        "speed_corner_hz": speed_corner_hz,
        "engine_firing_hz": engine_firing_hz,
        "engine_amplitude_mps2": engine_amplitude_mps2,
        "engine_harmonics": list(harmonics),
        "engine_sensor_gains": [float(g) for g in gains],
        "sensor_noise_mps2": sensor_noise_mps2,
        "profiler_radius_m": profiler_radius_m,
        "profiler_noise_m": profiler_noise_m,
        "contact": contact,
    }
    if measured is not None:
        label = name if name is not None else f"{measured.name}-{speed_kmh:.2f}kmh"
    else:
        label = name if name is not None else f"{chosen.name}-{speed_kmh:.2f}kmh-seed{seed}"
    return SimulatedRun(
        name=str(label),
        preset="measured" if measured is not None else chosen.name,
        seed=seed,
        fs_hz=fs_hz,
        time_s=time_s,
        speed_mps=speed,
        distance_m=distance,
        acc_left=acc[0],
        acc_right=acc[1],
        acc_axle=acc[2],
        prof_left=prof[0],
        prof_right=prof[1],
        eff_left=r[0],
        eff_right=r[1],
        orig_left=orig[0],
        orig_right=orig[1],
        speed_kmh=speed_kmh,
        speed_varies=speed_variation > 0,
        vehicle=params,
        terrain=profiles,
        effective_front_grid=eff_front,
        effective_rear_grid=eff_rear,
        soil=ground,
        contact_lost=response.contact_lost,
        solver=response.method,
        options=options,
        tyre_info={"front": front_info, "rear": rear_info},
        timings_s=timings,
    )
