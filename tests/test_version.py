"""The version is stated once per file that needs it, and every statement agrees.

``pyproject.toml`` (what pip installs), ``torchrl_r2.__version__`` (what users print),
``CITATION.cff`` (what a paper cites) and the newest release heading of ``CHANGELOG.md``
(what a release notes) must name the same version; a release cut that misses one fails here.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest
import yaml

import torchrl_r2

ROOT = Path(__file__).resolve().parents[1]
#: A Keep a Changelog release heading: ``## [1.2.3] - 2026-12-24``.
RELEASE_HEADING = re.compile(r"^## \[(?P<version>[^\]]+)\] - (?P<date>\d{4}-\d{2}-\d{2})$", re.MULTILINE)


def _pyproject_version() -> str:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]


def _citation_field(name: str) -> str:
    citation = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert name in citation, f"CITATION.cff has no top-level {name!r}"
    return str(citation[name])


def _latest_release() -> re.Match:
    text = (ROOT / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in text, "CHANGELOG.md keeps an [Unreleased] section above the releases"
    match = RELEASE_HEADING.search(text)
    assert match, "CHANGELOG.md has no release heading '## [X.Y.Z] - YYYY-MM-DD'"
    return match


def test_the_package_and_pyproject_name_the_same_version():
    assert torchrl_r2.__version__ == _pyproject_version()


def test_the_citation_names_the_version_and_its_date():
    assert _citation_field("version") == _pyproject_version()
    if not _pyproject_version().endswith(".dev0"):
        assert _citation_field("date-released") == _latest_release().group("date")


@pytest.mark.skipif(_pyproject_version().endswith(".dev0"), reason="a development version has no release heading")
def test_the_newest_changelog_release_is_the_version():
    release = _latest_release()
    assert release.group("version") == _pyproject_version()
    text = (ROOT / "CHANGELOG.md").read_text()
    assert text.index("## [Unreleased]") < release.start(), "[Unreleased] comes before the newest release"
