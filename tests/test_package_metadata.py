"""Package hygiene: licence, citation and changelog agree with the metadata."""

from __future__ import annotations

import importlib.metadata
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def test_license_file_matches_the_pep639_metadata():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text("utf-8"))["project"]
    assert project["license"] == "MIT"
    assert project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text("utf-8")
    assert text.startswith("MIT License") and "the effprof developers" in text
    assert project["keywords"] and project["urls"]
    assert "License :: OSI Approved :: MIT License" not in project["classifiers"]  # PEP 639


def test_citation_cites_the_software_the_method_and_robustica():
    text = (ROOT / "CITATION.cff").read_text("utf-8")
    assert text.startswith("cff-version: 1.2.0")
    assert "type: software" in text and "license: MIT" in text
    assert "10.35633/inmateh-63-23" in text  # Wang, Yan, Xie & Wang, INMATEH 63, 2021
    assert "10.1109/TNN.2009.2035920" in text  # Zarzoso & Comon 2010
    version = tomllib.loads((ROOT / "Cargo.toml").read_text("utf-8"))["package"]["version"]
    assert f"version: {version}" in text


def test_changelog_lists_the_unreleased_changes():
    text = (ROOT / "CHANGELOG.md").read_text("utf-8")
    assert text.startswith("# Changelog") and "## [Unreleased]" in text


def test_installed_metadata_has_the_license_expression():
    import effprof

    try:
        dist = importlib.metadata.distribution("effprof")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("effprof is not installed (development tree)")
    imported = Path(effprof.__file__).resolve()
    if not any(Path(dist.locate_file(f)).resolve() == imported for f in dist.files or ()):
        pytest.skip("the effprof imported is a development tree, not the installed package")
    meta = dist.metadata
    assert meta.get("License-Expression") == "MIT"
