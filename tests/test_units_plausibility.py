"""Units that cannot silently go wrong: declared units, plausibility messages, did-you-mean."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_pipeline import make_run

from effprof import pipeline
from effprof.io import RunError, read_run
from effprof.io.schema import VEHICLE_KEYS

FS = 100.0


def write_csv(path, columns, units=None):
    lines = [",".join(columns)]
    if units is not None:
        lines.append(",".join(units.get(name, "") for name in columns))
    data = np.column_stack(list(columns.values()))
    lines += [",".join(f"{v:.10g}" for v in row) for row in data]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def columns():
    rng = np.random.default_rng(0)
    n = 24000  # 240 s: 4.5 km/h over 300 m
    return {
        "t": np.arange(n) / FS,
        "acc_FL": rng.standard_normal(n) * 0.5,
        "acc_FR": rng.standard_normal(n) * 0.5,
        "acc_axle": rng.standard_normal(n) * 0.3,
        "v": np.full(n, 4.5),
    }


def read_quietly(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_run(*args, **kwargs)


def test_kmh_speed_column_read_as_mps_is_named(tmp_path, columns):
    path = write_csv(tmp_path / "run.csv", columns)
    fields = dict(left="acc_FL", right="acc_FR", time_column="t", speed_column="v")
    run = read_quietly(path, **fields)
    assert any("is it in km/h? then set --speed-units" in w for w in run.warnings)
    fixed = read_quietly(path, speed_units="km/h", **fields)
    assert fixed.speed_mps[0] == pytest.approx(1.25) and fixed.distance_m == pytest.approx(300)
    assert not any("km/h?" in w for w in fixed.warnings)


def test_speed_units_contradicting_the_units_row_is_an_error(tmp_path, columns):
    path = write_csv(tmp_path / "run.csv", columns, units={"v": "km/h", "t": "s"})
    with pytest.raises(RunError, match=r"'m/s'.*units row says 'km/h'"):
        read_run(
            path,
            left="acc_FL",
            right="acc_FR",
            time_column="t",
            speed_column="v",
            speed_units="m/s",
        )


def test_speed_kmh_given_in_mps_is_named(tmp_path, columns):
    path = write_csv(tmp_path / "run.csv", columns)
    run = read_quietly(path, left="acc_FL", right="acc_FR", sample_rate_hz=FS, speed_kmh=1.25)
    assert any("is it in m/s? 1.25 m/s = 4.5 km/h" in w for w in run.warnings)


def test_gravity_in_the_wrong_unit_is_named(tmp_path, columns):
    path = write_csv(tmp_path / "run.csv", {**columns, "acc_FL": columns["acc_FL"] * 0.01 + 1.0})
    run = read_quietly(path, left="acc_FL", right="acc_FR", sample_rate_hz=FS, speed_kmh=4.5)
    assert any(
        "'acc_FL' has mean 1, gravity in g" in w and 'units = "g"' in w for w in run.warnings
    )
    path = write_csv(tmp_path / "run2.csv", {**columns, "acc_FR": columns["acc_FR"] + 9.81})
    run = read_quietly(
        path, left="acc_FL", right="acc_FR", sample_rate_hz=FS, speed_kmh=4.5, units="g"
    )
    assert any("'acc_FR' has mean 9.81, gravity in m/s²" in w for w in run.warnings)


def test_accelerations_in_g_read_as_mps2_are_named_by_the_profile_rms():
    cfg = pipeline.EstimateConfig(method="integrate")
    run = make_run(length_m=80.0)
    assert not any("read as" in w for w in pipeline.estimate(run, cfg).report["warnings"])
    run.accel = {role: a / 9.80665 for role, a in run.accel.items()}  # g, read as m/s²
    message = [w for w in pipeline.estimate(run, cfg).report["warnings"] if "read as" in w]
    assert message and "are the accelerations in g but read as m/s²" in message[0]


def test_unknown_vehicle_key_is_an_error_with_did_you_mean(tmp_path, columns):
    write_csv(tmp_path / "run.csv", columns)
    toml = tmp_path / "run.toml"
    toml.write_text(
        '[run]\nfile = "run.csv"\nsample_rate_hz = 100\nspeed_kmh = 4.5\n'
        '[channels]\nleft = "acc_FL"\nright = "acc_FR"\n'
        "[vehicle]\ntrack_widht_m = 1.8\n"
    )
    with pytest.raises(
        RunError,
        match=r"unknown key 'track_widht_m' in \[vehicle\].*"
        "Did you mean 'track_width_m'",
    ):
        read_run(toml)


def test_the_simulators_vehicle_keys_are_known():
    from effprof.simulate.tractor import TractorParameters

    assert set(TractorParameters().to_dict()) <= set(VEHICLE_KEYS)


def test_did_you_mean_prefers_the_same_name_in_another_case(tmp_path, columns):
    path = write_csv(tmp_path / "run.csv", columns)
    with pytest.raises(RunError, match="no column 'acc_fl'.*Did you mean 'acc_FL'"):
        read_run(path, left="acc_fl", right="acc_FR", sample_rate_hz=FS, speed_kmh=4.5)


def test_missing_run_description_suggests_the_closest(tmp_path):
    (tmp_path / "field-road.toml").write_text("[run]\n")
    with pytest.raises(RunError, match="does not exist. Did you mean 'field-road.toml'"):
        read_run(tmp_path / "field_road.toml")


def test_estimate_section_sets_config_fields_per_run(tmp_path, columns):
    write_csv(tmp_path / "run.csv", columns)
    toml = tmp_path / "run.toml"
    body = (
        '[run]\nfile = "run.csv"\nsample_rate_hz = 100\nspeed_kmh = 4.5\n'
        '[channels]\nleft = "acc_FL"\nright = "acc_FR"\nnoise = "acc_axle"\n'
    )
    toml.write_text(body + '[estimate]\nmethod = "integrate"\ndx_m = 0.05\n')
    run = read_quietly(toml)
    cfg = pipeline.config_for(run)
    assert cfg.method == "integrate" and cfg.dx_m == 0.05
    assert pipeline.config_for(run, {"dx_m": 0.1}).dx_m == 0.1  # the command line wins
    toml.write_text(body + "[estimate]\ndx = 0.05\n")
    with pytest.raises(ValueError, match=r"\[estimate\] in .*run.toml: unknown estimate param"):
        pipeline.config_for(read_quietly(toml))
