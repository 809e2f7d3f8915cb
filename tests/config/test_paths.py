"""Tests of the configuration-folder lookup (offboard/paths.py)."""

from __future__ import annotations

import pytest

from offboard.config import paths


def test_source_tree_config_found():
    assert (paths.config_dir() / "vehicles" / "quad_x.toml").is_file()


def test_environment_overrides(monkeypatch, tmp_path):
    monkeypatch.setenv("IDAPBC_CONFIG", str(tmp_path))
    assert paths.config_dir() == tmp_path
    monkeypatch.setenv("IDAPBC_CONFIG", str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match="IDAPBC_CONFIG"):
        paths.config_dir()


def test_installed_location_used_without_a_source_tree(monkeypatch, tmp_path):
    installed = tmp_path / "share" / "idapbc-offboard" / "config"
    installed.mkdir(parents=True)
    monkeypatch.delenv("IDAPBC_CONFIG", raising=False)
    monkeypatch.setattr(paths, "_SOURCE", tmp_path / "no-source")
    monkeypatch.setattr(paths, "_INSTALLED", installed)
    assert paths.config_dir() == installed
