"""addon/dependencies.py: the cmeel prefix on sys.path, and the solver checks."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from foot_contact_physics.addon import dependencies


def test_add_cmeel_prefix_appends_each_prefix_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with_prefix, without_prefix = tmp_path / "site-packages", tmp_path / "other"
    folder = with_prefix / dependencies.CMEEL_SITE_PACKAGES
    folder.mkdir(parents=True)
    without_prefix.mkdir()
    monkeypatch.setattr(sys, "path", ["", str(without_prefix), str(with_prefix)])

    assert dependencies.add_cmeel_prefix() == [str(folder)]
    assert sys.path == ["", str(without_prefix), str(with_prefix), str(folder)]
    assert dependencies.add_cmeel_prefix() == []
    assert sys.path.count(str(folder)) == 1


def test_cmeel_prefix_is_where_pip_puts_pinocchio() -> None:
    import pinocchio

    assert (
        Path(pinocchio.__file__)
        .parents[1]
        .as_posix()
        .endswith(Path(dependencies.CMEEL_SITE_PACKAGES).as_posix())
    )


def test_check_solvers_passes_on_the_installed_solvers() -> None:
    checks = dependencies.check_solvers()
    assert [check.module for check in checks] == list(dependencies.SOLVERS)
    for check in checks:
        assert check.error is None, check
        assert check.version == dependencies.installed_version(dependencies.SOLVERS[check.module])
        assert os.path.isdir(check.location)


def test_installed_version_of_an_absent_distribution_is_none() -> None:
    assert dependencies.installed_version("no-such-distribution-foot-contact") is None
