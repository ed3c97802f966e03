"""The package carries its mission files: a non-editable install can run the demo."""

from __future__ import annotations

import tomllib

from gcs.cli import DEFAULT_CONFIG
from tests.conftest import ROOT


def test_the_shipped_configs_are_package_data() -> None:
    packaged = ROOT / "gcs" / "_configs"
    assert sorted(p.name for p in packaged.glob("*.toml")) == sorted(
        p.name for p in (ROOT / "configs").glob("*.toml"))
    with open(ROOT / "pyproject.toml", "rb") as f:
        meta = tomllib.load(f)
    assert "_configs/*.toml" in meta["tool"]["setuptools"]["package-data"]["gcs"]
    assert meta["project"]["license-files"] == ["LICENSE"]


def test_the_default_config_is_found_through_the_package() -> None:
    assert DEFAULT_CONFIG.is_file() and DEFAULT_CONFIG.name == "paper.toml"
    assert DEFAULT_CONFIG.read_bytes() == (ROOT / "configs" / "paper.toml").read_bytes()
