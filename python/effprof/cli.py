"""The ``effprof`` command line: estimate, check, validate, psd, batch and demo.

Exit codes: 0 success, 1 a problem with the data or the run description (message on stderr, no
traceback), 2 wrong usage (argparse), 130 interrupted.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import textwrap
import typing
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

__all__ = ["build_parser", "main"]

PROG = "effprof"

# run-description options: (flag, read_run keyword, metavar, type, help)
_RUN_OPTIONS: tuple[tuple[str, str, str, Any, str], ...] = (
    ("--file", "file", "PATH", str, "data file (replaces [run] file of a TOML run)"),
    ("--fs", "sample_rate_hz", "HZ", float, "sampling rate in Hz ([run] sample_rate_hz)"),
    ("--time-column", "time_column", "COLUMN", str, "time column in seconds ([run] time_column)"),
    ("--speed-kmh", "speed_kmh", "KMH", float, "constant speed in km/h ([run] speed_kmh)"),
    ("--speed-column", "speed_column", "COLUMN", str, "speed column ([run] speed_column)"),
    (
        "--speed-units",
        "speed_units",
        "UNIT",
        str,
        "speed column units: m/s or km/h ([run] speed_units; default: the units row, else m/s)",
    ),
    (
        "--distance-column",
        "distance_column",
        "COLUMN",
        str,
        "distance travelled (encoder, m) instead of a speed ([run] distance_column)",
    ),
    ("--name", "name", "NAME", str, "run name ([run] name; default: the data file's stem)"),
    ("--left", "left", "COLUMN", str, "left wheel-centre acceleration ([channels] left)"),
    ("--right", "right", "COLUMN", str, "right wheel-centre acceleration ([channels] right)"),
    ("--noise", "noise", "COLUMN", str, "axle-midpoint acceleration ([channels] noise)"),
    ("--units", "units", "UNIT", str, "acceleration units: m/s2 or g ([channels] units)"),
    ("--reference-left", "reference_left", "COLUMN", str, "measured left profile ([reference])"),
    ("--reference-right", "reference_right", "COLUMN", str, "measured right profile"),
    ("--reference-units", "reference_units", "UNIT", str, "profile units: m or mm"),
    ("--truth-left", "truth_left", "COLUMN", str, "true left effective profile ([truth])"),
    ("--truth-right", "truth_right", "COLUMN", str, "true right effective profile ([truth])"),
    ("--truth-units", "truth_units", "UNIT", str, "true-profile units: m or mm"),
)

# estimation options that get a short alias (the field name without its unit suffix)
_UNIT_SUFFIXES = ("_cpm", "_m", "_hz", "_s")

_RUN_HELP = """\
A RUN is a TOML run description (channel names, units, sampling, speed; data path relative
to the TOML file) or a bare data file (.csv/.mat/.npz/.tdms/.h5) described by the options
below. Options override the TOML fields."""

_EXAMPLES = {
    "estimate": """\
examples:
  effprof estimate field-road.toml -o out/
  effprof estimate run.csv --left acc_l --right acc_r --noise acc_mid --fs 1000 \\
      --speed-kmh 3.58 -o out/
  effprof estimate run.toml -o out/ --method integrate --band 0.05 2 --dx 0.02
  effprof estimate run.toml -o out/ --json > report.json
  effprof estimate run.toml -o out/ --export crg,mat,psd,parquet

writes OUT/profiles.csv (distance_m,left_m,right_m), OUT/profiles.npz, OUT/report.json and
OUT/figures/; OUT appears complete or not at all.""",
    "check": """\
examples:
  effprof check field-road.toml
  effprof check run.csv --left acc_l --right acc_r --noise acc_mid --fs 1000 --speed-kmh 3.58
  effprof check run.toml --json""",
    "validate": """\
examples:
  effprof validate road-2.56.toml road-3.58.toml road-5.41.toml
  effprof validate runs/*.toml --csv table1.csv --figure table1
  effprof validate run.csv --left acc_l --right acc_r --fs 1000 --speed-kmh 3.58 \\
      --reference-left prof_l --reference-right prof_r --reference-units mm""",
    "psd": """\
examples:
  effprof psd grass-field.toml
  effprof psd grass-field.toml --psd-band 0.1 2 --json""",
    "batch": """\
examples:
  effprof batch campaign.csv -o results/ --group-by field,speed_kmh
  effprof batch campaign.csv -o results/ --workers 8 --no-figures
  effprof batch campaign.csv -o results/ --scheduler tcp://10.0.0.5:8786
  effprof batch runs/*.toml -o results/
  effprof batch a.csv b.csv --left acc_l --right acc_r --fs 500 --speed-kmh 4 -o results/

campaign.csv: a header row with 'run' (run TOML relative to the manifest) and any metadata:
  run,field,speed_kmh,tyre_kpa,repeat
  runs/road-3.toml,road,3,120,1""",
    "demo": """\
examples:
  effprof demo
  effprof demo --quick --out /tmp/effprof-demo""",
}


_EF_NOTE = (
    "E_f = mean((estimate - measured) / measured) in % (Eq. 10): > 0 the estimate lies above "
    "the measurement on average; 'E_f excl.' counts the points left out because |measured| "
    "is near zero (below ef_threshold_rel x its RMS), where the ratio is meaningless."
)


class _Usage(Exception):
    """A usage problem found after parsing (reported like an argparse error, exit 2)."""


# ------------------------------------------------------------------------ estimation options


def _config_class() -> Any:
    try:
        from effprof.config import EstimateConfig
    except ImportError:
        return None
    return EstimateConfig


def _none_or(convert: Any) -> Any:
    def parse(text: str) -> Any:
        if text.strip().lower() in ("none", "auto", "default"):
            return None
        return convert(text)

    parse.__name__ = getattr(convert, "__name__", "value")
    return parse


def _int_list(text: str) -> Any:
    """'-1,1,0' -> [-1, 1, 0]; '1' -> 1 (used for array-like options such as kurtsign)."""
    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        values = [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected integers separated by commas, got {text!r}"
        ) from None
    return values[0] if len(values) == 1 else values


def _add_config_options(parser: argparse.ArgumentParser, taken: set[str]) -> None:
    """One option per EstimateConfig field, typed and helped by the field (effprof.config)."""
    config = _config_class()
    group = parser.add_argument_group(
        "estimation options (EstimateConfig fields; defaults in parentheses)"
    )
    if config is None:
        return
    try:
        hints = typing.get_type_hints(config)
    except Exception:  # unresolvable annotations: fall back to the defaults' types
        hints = {}
    primary = {f"--{f.name.replace('_', '-')}" for f in dataclasses.fields(config)}
    for field in dataclasses.fields(config):
        if field.default is not dataclasses.MISSING:
            default = field.default
        elif field.default_factory is not dataclasses.MISSING:
            default = field.default_factory()
        else:
            default = None
        kind = hints.get(field.name, type(default))
        flags = [f"--{field.name.replace('_', '-')}"]
        for suffix in _UNIT_SUFFIXES:
            if field.name.endswith(suffix):
                alias = f"--{field.name[: -len(suffix)].replace('_', '-')}"
                if alias not in primary and alias not in taken:
                    flags.insert(0, alias)
                break
        if any(flag in taken for flag in flags):
            continue
        taken.update(flags)
        help_text = field.metadata.get("help") or f"EstimateConfig.{field.name}"
        kwargs: dict[str, Any] = {"dest": f"cfg__{field.name}", "default": argparse.SUPPRESS}
        origin = typing.get_origin(kind)
        args = typing.get_args(kind)
        optional = type(None) in args
        if optional:
            inner = [a for a in args if a is not type(None)]
            kind = inner[0] if len(inner) == 1 else Any
            origin, args = typing.get_origin(kind), typing.get_args(kind)
        if kind is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif origin is tuple or isinstance(default, tuple):
            element = args[0] if args else float
            kwargs.update(
                nargs=len(args) if args else 2,
                type=element,
                metavar=("LOW", "HIGH") if len(args or (0, 0)) == 2 else None,
            )
        elif origin is typing.Literal:
            kwargs.update(type=str, choices=args, metavar="{" + ",".join(args) + "}")
        elif kind in (int, float, str):
            convert = _none_or(kind) if optional else kind
            kwargs.update(type=convert, metavar=_metavar(field.name, kind))
        else:
            kwargs.update(type=_none_or(_int_list), metavar="INTS")
        if isinstance(default, tuple):
            shown = " ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in default)
        else:
            shown = "none" if default is None else default
        kwargs["help"] = f"{help_text} ({shown})"
        group.add_argument(*flags, **kwargs)


def _metavar(name: str, kind: Any) -> str:
    for suffix, metavar in (("_cpm", "CPM"), ("_m", "METRES"), ("_hz", "HZ")):
        if name.endswith(suffix):
            return metavar
    return "N" if kind is int else ("X" if kind is float else "TEXT")


def _given_config(args: argparse.Namespace) -> dict[str, Any]:
    given = {
        key[len("cfg__") :]: value for key, value in vars(args).items() if key.startswith("cfg__")
    }
    for key, value in given.items():
        if isinstance(value, list) and key.endswith("_cpm"):
            given[key] = tuple(value)
    return given


def _make_config(args: argparse.Namespace) -> Any:
    config = _config_class()
    if config is None:
        raise _PipelineMissing()
    try:
        return config(**_given_config(args))
    except (ValueError, TypeError) as exc:
        raise _Usage(f"invalid estimation option: {exc}") from exc


def _run_config(args: argparse.Namespace, run: Any, config: Any) -> Any:
    """The run description's [estimate] section under the options given on the command line."""
    if not (getattr(run, "meta", {}) or {}).get("estimate"):
        return config
    from effprof.pipeline import config_for

    return config_for(run, _given_config(args))


class _PipelineMissing(Exception):
    pass


class _OutputError(Exception):
    """Writing the results failed (disk full, permissions, a file in the way...)."""


# ------------------------------------------------------------------------------- the parser


class _Formatter(argparse.RawDescriptionHelpFormatter):
    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=32, width=100)


def _add_common(parser: argparse.ArgumentParser, top: bool = False) -> None:
    default = False if top else argparse.SUPPRESS
    parser.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        default=default,
        help="print nothing but errors (and --json output); no progress bars",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        default=default,
        help="machine-readable JSON on stdout instead of the summary",
    )


def _add_figure_options(parser: argparse.ArgumentParser, no_figures_help: str) -> None:
    """--no-figures and --formats, for the commands that write figures into OUT."""
    parser.add_argument("--no-figures", action="store_true", help=no_figures_help)
    parser.add_argument(
        "--formats",
        nargs="+",
        default=["png", "svg"],
        metavar="FMT",
        choices=["png", "svg", "pdf"],
        help="figure formats (png svg)",
    )


def _add_run_options(parser: argparse.ArgumentParser) -> set[str]:
    group = parser.add_argument_group("run description (override or replace the TOML fields)")
    for flag, key, metavar, kind, help_text in _RUN_OPTIONS:
        group.add_argument(
            flag, dest=f"run__{key}", metavar=metavar, type=kind, default=None, help=help_text
        )
    return {flag for flag, *_ in _RUN_OPTIONS}


def _version_text(version: str) -> str:
    """effprof's version, the instruction set its core chose here, and NumPy/SciPy versions."""
    import numpy
    import scipy

    from effprof import _core

    simd = getattr(_core, "simd_path", lambda: "unknown (core built without simd_path)")()
    return (
        f"{PROG} {version} (Rust core SIMD path: {simd}; numpy {numpy.__version__}, "
        f"scipy {scipy.__version__}; Python {sys.version.split()[0]})"
    )


class _VersionAction(argparse.Action):
    """``--version``: the text is built only when asked for (it imports SciPy)."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> None:
        from effprof import __version__

        print(_version_text(__version__))  # stdout, like argparse's own version action
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of the ``effprof`` command."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        formatter_class=_Formatter,
        description=textwrap.fill(
            "Effective terrain profiles under a tractor's front wheels from wheel-centre "
            "accelerations (RobustICA), with roughness statistics (PSD, C, W, ISO 8608) and "
            "validation against a profiler (RMSE, E_f).",
            96,
        ),
        epilog="examples:\n"
        "  effprof estimate field-road.toml -o out/\n"
        "  effprof check field-road.toml\n"
        "  effprof validate road-2.56.toml road-3.58.toml road-5.41.toml\n"
        "  effprof psd grass-field.toml\n"
        "  effprof demo --quick\n\n"
        "exit codes: 0 success, 1 error in the data or run description, 2 wrong usage.\n"
        "'effprof COMMAND --help' shows the options of each command.",
    )
    parser.add_argument(
        "--version",
        action=_VersionAction,
        help="show effprof's version, the SIMD path of its core, NumPy and SciPy versions",
    )
    _add_common(parser, top=True)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    def command(name: str, help_text: str, description: str) -> argparse.ArgumentParser:
        paragraphs = [textwrap.fill(p, 96) for p in description.split("\n\n")]
        sub = commands.add_parser(
            name,
            help=help_text,
            description="\n\n".join(paragraphs),
            epilog=_EXAMPLES.get(name),
            formatter_class=_Formatter,
        )
        _add_common(sub)
        return sub

    sub = command(
        "estimate",
        "estimate effective profiles and write them with a report",
        "Estimate the left and right effective profiles of a run, check the method's "
        "assumptions, compute roughness statistics (and validation errors when the "
        "run has a profiler reference), and write everything to OUT.\n\n" + _RUN_HELP,
    )
    sub.add_argument("run", metavar="RUN", help="run description (.toml) or data file")
    sub.add_argument("-o", "--out", required=True, metavar="OUT", help="output directory")
    _add_figure_options(sub, "do not draw figures")
    sub.add_argument(
        "--export",
        metavar="LIST",
        default=None,
        help="also write, inside OUT, any of: crg (OpenCRG road surface profile.crg, the two "
        "tracks at +-track/2: needs [vehicle] track_width_m), mat (MATLAB profiles.mat), psd "
        "(psd.csv: n, G(n) and fit per track; psd_fit.csv: C, W, R2, ISO class), parquet "
        "(profiles.parquet, needs pyarrow: effprof[parquet]); comma separated, e.g. crg,mat",
    )
    _add_config_options(sub, _add_run_options(sub))
    sub.set_defaults(handler=_cmd_estimate)

    sub = command(
        "check",
        "print the checks of the method's assumptions",
        "Covariance and correlation of the channel displacements, kurtosis and "
        "normalised kurtosis with sub/super-Gaussian labels, channel count vs sources "
        "and the covariance condition number.\n\n" + _RUN_HELP,
    )
    sub.add_argument("run", metavar="RUN", help="run description (.toml) or data file")
    _add_config_options(sub, _add_run_options(sub))
    sub.set_defaults(handler=_cmd_check)

    sub = command(
        "validate",
        "compare estimates with profiler measurements (Table 1)",
        "Estimate each run and compare with its measured profiles: RMSE (Eq. 9), "
        "E_f (Eq. 10: the mean of (estimate - measured) / measured in %, so E_f > 0 when the "
        "estimate lies above the measurement on average; points where |measured| is below "
        "--ef-threshold-rel x its RMS are left out, their count is 'E_f excl.'), normalised "
        "RMSE, correlation and "
        "lag, in the layout of the paper's Table 1.\n\n" + _RUN_HELP,
    )
    sub.add_argument("runs", nargs="+", metavar="RUN", help="run descriptions or data files")
    sub.add_argument("--csv", metavar="FILE", help="also write the table as CSV")
    sub.add_argument(
        "--figure",
        metavar="PATH",
        help="also draw the table as a bar chart (PATH.png and PATH.svg)",
    )
    _add_config_options(sub, _add_run_options(sub))
    sub.set_defaults(handler=_cmd_validate)

    sub = command(
        "psd",
        "roughness statistics: PSD fit C, W, ISO 8608 class, RMS",
        "Spatial PSD (Welch), power-law fit G(n) = C n^-W with R2 over the band, "
        "ISO 8608 class and Gd(n0), band RMS; the profiler's original profile next to "
        "the effective one when the run has a reference.\n\n" + _RUN_HELP,
    )
    sub.add_argument("run", metavar="RUN", help="run description (.toml) or data file")
    _add_config_options(sub, _add_run_options(sub))
    sub.set_defaults(handler=_cmd_psd)

    sub = command(
        "batch",
        "process a measurement campaign (many runs) in parallel into one table",
        "Estimate and validate every run of a campaign: a manifest CSV (column 'run' = each "
        "run's TOML path relative to the manifest, every other column metadata copied into the "
        "results) or a list of runs. Writes OUT/campaign.csv (one row per run, in manifest "
        "order, with status and error), OUT/campaign.json, the grouped summary OUT/campaign-"
        "summary.{csv,txt} (paper's Table 1 layout), OUT/figures/ and each run's estimate "
        "output under OUT/runs/<name>/. Runs execute in local worker processes (one thread "
        "each) or on a Dask cluster (--scheduler). Finished runs are recorded as they finish; "
        "rerunning the command skips runs whose results are current (same input bytes, "
        "parameters and effprof version) and retries failed or changed ones, so an interrupted "
        "batch resumes. Exit code 0 when every run is ok, 1 when some failed (the table is "
        "still complete), 2 for usage errors.\n\n" + _RUN_HELP,
    )
    sub.add_argument(
        "runs", nargs="+", metavar="RUN", help="a manifest (.csv with a 'run' column) or runs"
    )
    sub.add_argument("-o", "--out", required=True, metavar="OUT", help="campaign folder")
    sub.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="local worker processes (the number of cores)",
    )
    sub.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run on the Dask cluster of this scheduler (e.g. tcp://host:8786; effprof[dask])",
    )
    sub.add_argument(
        "--group-by",
        metavar="COLUMNS",
        default=None,
        help="metadata columns of the grouped summary, comma separated (all runs together)",
    )
    _add_figure_options(sub, "no per-run or summary figures")
    _add_config_options(sub, _add_run_options(sub))
    sub.set_defaults(handler=_cmd_batch)

    sub = command(
        "stream",
        "effective profiles of a stream, written as they become final",
        "Estimate the effective profiles block by block as samples arrive (raw samples on "
        "standard input or from a file, an .npy array, or a run), with a fixed latency; "
        "OUT/profiles.csv grows as the profile becomes final, OUT/report.json is written at "
        "the end. Only the kinematic and integrate methods stream.\n\n" + _RUN_HELP,
    )
    from effprof import stream_cli

    stream_cli.add_arguments(sub)
    sub.epilog = stream_cli.EXAMPLES
    _add_config_options(sub, _add_run_options(sub))
    sub.set_defaults(handler=_cmd_stream)

    sub = command(
        "demo",
        "simulate runs, estimate and validate them (end-to-end demo)",
        "Simulate tractor runs, estimate their effective profiles and compare with "
        "the simulated truth; writes everything to --out.",
    )
    sub.add_argument(
        "--out", default="effprof-demo", metavar="DIR", help="output directory (./effprof-demo)"
    )
    sub.add_argument("--quick", action="store_true", help="60 m runs instead of 200 m")
    sub.add_argument(
        "--length", type=float, default=None, metavar="METRES", help="record length of each run"
    )
    sub.add_argument("--no-figures", action="store_true", help="do not draw figures")
    sub.set_defaults(handler=_cmd_demo)
    return parser


# --------------------------------------------------------------------------------- helpers


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {
        key[len("run__") :]: value
        for key, value in vars(args).items()
        if key.startswith("run__") and value is not None
    }


def _input_files(args: argparse.Namespace, run: Any = None, paths: Sequence[str] = ()) -> list[Any]:
    """Every file a command reads (outputs may never be, contain or replace one of them)."""
    found = [*paths, getattr(args, "run", None), getattr(args, "run__file", None)]
    found += list(getattr(args, "runs", None) or ())
    if run is not None:
        found += [run.meta.get("file"), run.meta.get("toml")]
    return [p for p in found if p]


def _read(args: argparse.Namespace, path: str) -> Any:
    from effprof.io import read_run

    overrides = _overrides(args)
    stop = getattr(args, "cfg__stop_speed_mps", None)
    if stop is not None:  # the reader's standing-still warnings use the estimate's threshold
        overrides["stop_speed_mps"] = stop
    return read_run(path, progress=None if not args.quiet else False, **overrides)


def _progress(args: argparse.Namespace, total: int, desc: str) -> Any:
    if args.quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, leave=False)


def _estimate(args: argparse.Namespace, run: Any, config: Any) -> Any:
    from effprof import pipeline

    stages = getattr(pipeline, "STAGES", ())
    bar = _progress(args, len(stages), run.name)
    try:
        # the run is read for this estimate only: its full-rate arrays go once decimated
        return pipeline.estimate(
            run, _run_config(args, run, config), progress=bar, release_input=True
        )
    finally:
        if bar is not None:
            bar.close()


def _emit_json(data: Any) -> None:
    from effprof.serialize import dumps

    sys.stdout.write(dumps(data))


def _say(args: argparse.Namespace, text: str = "") -> None:
    if not args.quiet and not args.json:
        print(text)


def _fmt(value: Any, digits: int = 2, scale: float = 1.0) -> str:
    from effprof.tables import format_number

    return format_number(value, digits, scale)


def _run_line(run: Any) -> str:
    import numpy as np

    speed = np.asarray(run.speed_mps)  # no km/h copy of a long record: the figures only
    mean, low, high = (float(f(speed)) * 3.6 for f in (np.mean, np.min, np.max))
    speed_text = (
        f"{mean:.2f} km/h" if high - low < 1e-9 else f"{mean:.2f} km/h mean ({low:.2f}-{high:.2f})"
    )
    return (
        f"run {run.name}: {run.n_samples} samples at {run.fs_hz:g} Hz ({run.duration_s:.1f} s), "
        f"{speed_text}, {run.distance_m:.1f} m; channels "
        + ", ".join(f"{role}={column}" for role, column in run.meta.get("channels", {}).items())
    )


def _roughness_table(estimate: Any) -> str:
    from effprof.tables import roughness_table

    return roughness_table(estimate.roughness)


def _band_text(estimate: Any) -> str:
    stats = estimate.roughness.get("left")
    band = getattr(stats, "band_cpm", None)
    rms_band = getattr(stats, "rms_band_cpm", None)
    text = f"fit band {band[0]:g}-{band[1]:g} cycles/m" if band else ""
    if rms_band:
        text += f", RMS band {rms_band[0]:g}-{rms_band[1]:g} cycles/m"
    return text


def _validation_table(estimate: Any, run: Any) -> str | None:
    from effprof.batch import BatchResult, format_table1, table1_rows

    if not estimate.validation:
        return None
    result = BatchResult(
        path=Path(run.meta.get("file", run.name)),
        run=run,
        estimate=estimate,
        validation=estimate.validation,
    )
    return format_table1(table1_rows([result]))


def _warnings_block(messages: Sequence[str]) -> str:
    unique = list(dict.fromkeys(str(m) for m in messages))
    return "\n".join(["warnings:"] + [f"  - {m}" for m in unique]) if unique else ""


def _estimate_warnings(estimate: Any, run: Any) -> list[str]:
    report = getattr(estimate, "report", {}) or {}
    return list(report.get("warnings", [])) or list(run.meta.get("warnings", []))


# -------------------------------------------------------------------------------- commands


def _cmd_estimate(args: argparse.Namespace) -> int:
    from effprof import export
    from effprof import report as report_mod

    config = _make_config(args)
    try:
        exports = export.parse_exports(args.export)
    except ValueError as exc:
        raise _Usage(f"--export: {exc}") from exc
    run = _read(args, args.run)
    inputs = _input_files(args, run)
    report_mod.check_output(args.out, inputs)  # refuse before the work, not after
    export.check_exports(run, exports)
    run_line = _run_line(run)  # of the run as read (the estimate releases its full-rate arrays)
    estimate = _estimate(args, run, config)
    try:
        report = report_mod.write_outputs(
            estimate,
            args.out,
            figures=not args.no_figures,
            formats=tuple(args.formats),
            inputs=inputs,
            exports=exports,
        )
    except OSError as exc:
        raise _OutputError(f"cannot write the output directory {args.out}: {exc}") from exc
    if args.json:
        _emit_json({"out": str(args.out), "report": report})
        return 0
    _say(args, run_line)
    _say(
        args,
        f"method {estimate.method}; {_band_text(estimate)}; grid step "
        f"{estimate.config.dx_m:g} m, {estimate.distance_m.size} points",
    )
    _say(args, f"wrote {args.out}: " + _written_text(report))
    _say(args)
    _say(args, "roughness (" + _band_text(estimate) + ")")
    _say(args, _roughness_table(estimate))
    table = _validation_table(estimate, run)
    if table:
        _say(args)
        _say(args, "validation (estimate vs measured profile)")
        _say(args, table)
        _say(args, _EF_NOTE)
    block = _warnings_block(_estimate_warnings(estimate, run))
    if block:
        _say(args)
        _say(args, block)
    return 0


def _written_text(report: dict[str, Any]) -> str:
    """What write_outputs wrote (it returns the report, with the figures entry filled in)."""
    text = "profiles.csv, profiles.npz, report.json"
    if report.get("exports"):
        text += ", " + ", ".join(report["exports"])
    figures = report.get("figures")
    if isinstance(figures, list) and figures:
        text += f" and {len(figures)} figure files in figures/"
    elif isinstance(figures, dict):
        text += f" (figures skipped: {figures.get('skipped', 'no reason given')})"
    return text


def _cmd_check(args: argparse.Namespace) -> int:
    from effprof import pipeline

    config = _make_config(args)
    run = _read(args, args.run)
    checks = pipeline.check(run, _run_config(args, run, config))
    if args.json:
        _emit_json({"run": run.name, "checks": checks.to_dict()})
        return 0
    _say(args, _run_line(run))
    _say(args, "assumption checks on the band-limited channel displacements")
    _say(args, checks.table())
    block = _warnings_block(run.meta.get("warnings", []))
    if block:
        _say(args)
        _say(args, block)
    return 0


def _cmd_psd(args: argparse.Namespace) -> int:
    config = _make_config(args)
    run = _read(args, args.run)
    run_line = _run_line(run)  # of the run as read (the estimate releases its full-rate arrays)
    estimate = _estimate(args, run, config)
    if args.json:
        _emit_json(
            {
                "run": run.name,
                "method": estimate.method,
                "roughness": {
                    k: r.to_dict(include_spectrum=False) for k, r in estimate.roughness.items()
                },
            }
        )
        return 0
    _say(args, run_line)
    _say(args, f"method {estimate.method}; {_band_text(estimate)}")
    _say(args, _roughness_table(estimate))
    changes = _original_to_effective(estimate)
    if changes:
        _say(args)
        _say(args, "original (profiler) -> effective (estimated)")
        for line in changes:
            _say(args, "  " + line)
    if not estimate.reference:
        _say(
            args,
            "(no profiler reference in this run: add [reference] to compare the original "
            "profile with the effective one)",
        )
    block = _warnings_block(_estimate_warnings(estimate, run))
    if block:
        _say(args)
        _say(args, block)
    return 0


def _original_to_effective(estimate: Any) -> list[str]:
    """Per track: how RMS, C and W change from the measured to the effective profile."""
    lines = []
    for track in ("left", "right"):
        original = estimate.roughness.get(f"reference_{track}")
        effective = estimate.roughness.get(track)
        if original is None or effective is None:
            continue
        rms_change = 100.0 * (effective.rms_m / original.rms_m - 1.0)
        lines.append(
            f"{track}: RMS {original.rms_m * 1e3:.1f} -> {effective.rms_m * 1e3:.1f} mm "
            f"({rms_change:+.0f} %), C {original.C_m3 * 1e8:.0f} -> {effective.C_m3 * 1e8:.0f} "
            f"x1e-8 m3 (x{effective.C_m3 / original.C_m3:.2f}), W {original.W:.2f} -> "
            f"{effective.W:.2f}"
        )
    return lines


def _cmd_validate(args: argparse.Namespace) -> int:
    from effprof._atomic import check_output_file
    from effprof.batch import TABLE1_COLUMNS, format_table1, run_batch, table1_rows, write_rows_csv

    config = _make_config(args)
    inputs = _input_files(args)
    if args.csv:  # refused before the work, not after
        header = (",".join(TABLE1_COLUMNS) + "\r\n").encode()
        check_output_file(args.csv, inputs=inputs, signature=header)
    if args.figure:
        for fmt in ("png", "svg"):
            check_output_file(f"{args.figure}.{fmt}", inputs=inputs, signature=b"effprof")
    results = run_batch(
        args.runs,
        config,
        overrides=_overrides(args),
        validate=True,
        require_reference=True,
        progress=None if not args.quiet else False,
    )
    rows = table1_rows(results)
    failed = [r for r in results if not r.ok]
    if args.csv and rows:
        write_rows_csv(rows, args.csv, TABLE1_COLUMNS, inputs=inputs)
    figure_paths = []
    if args.figure and rows:
        from effprof.plots import validation_figure

        figure_paths = validation_figure(
            [r for r in rows if r["against"] == "reference"] or rows,
            args.figure,
            formats=("png", "svg"),
            inputs=inputs,
        )
    if args.json:
        _emit_json(
            {
                "rows": rows,
                "errors": {str(r.path): r.error for r in failed},
                "warnings": {
                    r.name: _estimate_warnings(r.estimate, r.run) for r in results if r.ok
                },
                "csv": args.csv if args.csv and rows else None,
                "figures": figure_paths,
            }
        )
    else:
        if rows:
            _say(args, "validation (paper's Table 1 layout; RMSE Eq. 9, E_f Eq. 10)")
            _say(args, format_table1(rows))
            _say(args, _EF_NOTE)
        if args.csv and rows:
            _say(args, f"wrote {args.csv}")
        if figure_paths:
            _say(args, "wrote " + ", ".join(str(p) for p in figure_paths))
        ok = [r for r in results if r.ok]
        messages = [
            f"{r.name}: {w}" if len(ok) > 1 else w
            for r in ok
            for w in _estimate_warnings(r.estimate, r.run)
        ]
        block = _warnings_block(messages)
        if block and not args.quiet:
            _say(args)
            _say(args, block)
    for result in failed:
        print(f"{PROG}: error: {result.path}: {result.error}", file=sys.stderr)
    return 1 if failed else 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from effprof.campaign import (
        FolderError,
        ManifestError,
        MissingDask,
        SchedulerUnavailable,
        run_campaign,
    )

    _make_config(args)  # invalid options: a usage error before anything starts
    if args.workers is not None and args.scheduler is not None:
        raise _Usage("--workers is for local processes; with --scheduler the cluster decides")
    group_by = [c.strip() for c in (args.group_by or "").split(",") if c.strip()]
    try:
        result = run_campaign(
            args.runs,
            args.out,
            config=_given_config(args),  # each run's [estimate] fills in the rest
            overrides=_overrides(args),
            workers=args.workers,
            scheduler=args.scheduler,
            group_by=group_by,
            figures=not args.no_figures,
            formats=tuple(args.formats),
            progress=None if not args.quiet else False,
        )
    except (ManifestError, FolderError, MissingDask, SchedulerUnavailable) as exc:
        raise _Usage(str(exc)) from exc
    except KeyboardInterrupt:
        print(
            f"{PROG}: finished runs are recorded in {args.out}; rerun the same command to resume",
            file=sys.stderr,
        )
        raise
    out = Path(args.out)
    if args.json:
        import json

        _emit_json(json.loads((out / "campaign.json").read_text(encoding="utf-8")))
    else:
        counts = ", ".join(f"{n} {status}" for status, n in sorted(result.counts.items()))
        _say(
            args,
            f"{len(result.rows)} runs: {counts} ({result.skipped} current results kept, "
            f"{result.processed} processed in {result.elapsed_s:.1f} s)",
        )
        _say(args, result.summary_text)
        written = "campaign.csv, campaign.json, campaign-summary.csv, campaign-summary.txt, runs/"
        if result.figures:
            written += ", figures/"
        _say(args, f"wrote {out}: {written}")
    for row in result.rows:
        if row["status"] == "error":
            print(f"{PROG}: error: {row['run']}: {row['error']}", file=sys.stderr)
    return result.exit_code


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _cmd_stream(args: argparse.Namespace) -> int:
    from effprof.stream_cli import run_stream

    return run_stream(args, _make_config(args), _overrides(args), _say)


def _cmd_demo(args: argparse.Namespace) -> int:
    from effprof import demo

    result = demo.run_demo(
        Path(args.out),
        quick=args.quick,
        length_m=args.length,
        figures=not args.no_figures,
        progress=not args.quiet,
    )
    if args.json:
        _emit_json(result)
    else:
        _say(args, result["summary"])
        _say(args, f"\nreports, figures and tables written to {result['out_dir']}")
    return 0


# ------------------------------------------------------------------------------------ main


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``effprof`` command; returns the exit code (0 ok, 1 data error, 2 usage)."""
    from effprof.io import RunError, RunWarning
    from effprof.io.allocator import return_large_blocks_to_the_os

    return_large_blocks_to_the_os()  # a long record's stages do not stack in memory

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    if not getattr(args, "command", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        with warnings.catch_warnings():
            # run warnings reach the user through the summary's warning list
            warnings.simplefilter("ignore", RunWarning)
            return int(args.handler(args))
    except _Usage as exc:
        parser_for = _subparser(parser, args.command)
        parser_for.print_usage(sys.stderr)
        print(f"{PROG} {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except _PipelineMissing:
        print(
            f"{PROG}: error: the estimation pipeline (effprof.pipeline) is not available in "
            "this installation",
            file=sys.stderr,
        )
        return 1
    except (RunError, ValueError, _OutputError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    except ImportError as exc:  # e.g. PlotsUnavailable from --figure, a missing format extra
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        # the reader went away (e.g. `effprof ... | head`): stop quietly
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):  # stdout without a file descriptor (captured)
            pass
        return 1
    except OSError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    except MemoryError:
        print(
            f"{PROG}: error: out of memory; free memory, cut the run into shorter records or "
            "use a larger --dx",
            file=sys.stderr,
        )
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return cast("argparse.ArgumentParser", action.choices.get(name, parser))
    return parser


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
