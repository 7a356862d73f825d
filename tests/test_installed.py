"""The package in use is the installed one, with its own freshly built extension."""

from __future__ import annotations

import importlib.metadata
import importlib.util
from pathlib import Path

import effprof
import effprof._core as core


def test_core_is_loaded_from_the_package_directory():
    package_dir = Path(effprof.__file__).resolve().parent
    core_file = Path(core.__file__).resolve()
    assert core_file.parent == package_dir, (
        f"effprof._core was loaded from {core_file}, not from the package at {package_dir}"
    )
    assert importlib.util.find_spec("effprof._core").origin == core.__file__


def test_no_second_extension_build_can_shadow_the_core():
    package_dir = Path(effprof.__file__).resolve().parent
    builds = sorted(
        p.name for p in package_dir.glob("_core*") if p.suffix in {".so", ".pyd", ".dylib"}
    )
    assert builds == [Path(core.__file__).name], f"several builds of _core: {builds}"


def test_version_matches_package_metadata():
    assert effprof.__version__ == importlib.metadata.version("effprof")
    assert core.__version__ == effprof.__version__
