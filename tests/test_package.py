"""The one resolver of the configuration and dashboard folders (twin/resources.py) and
``twin --version``. The built wheel itself, installed away from the checkout, is
checked by .ci/wheel_check (a minute or more: a fresh virtual environment)."""

from __future__ import annotations

import importlib.metadata
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import twin
from twin import params, resources
from twin.cli import main
from twin.comfort.config import default_path

ROOT = Path(__file__).resolve().parents[1]


def project_version() -> str:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]


def test_a_checkout_reads_its_own_folders(monkeypatch):
    monkeypatch.delenv("TWIN_CONFIG_DIR", raising=False)
    monkeypatch.delenv("TWIN_WEB_DIR", raising=False)
    assert resources.source_root() == ROOT
    assert params.config_dir() == resources.config_dir() == ROOT / "config"
    assert resources.web_dir() == ROOT / "web"
    assert resources.shown(ROOT / "config" / "server.toml") == "config/server.toml"


def test_the_environment_overrides_both_folders_everywhere(monkeypatch, tmp_path):
    monkeypatch.setenv("TWIN_CONFIG_DIR", str(tmp_path / "c"))
    monkeypatch.setenv("TWIN_WEB_DIR", str(tmp_path / "w"))
    assert params.config_dir() == tmp_path / "c"
    assert default_path() == tmp_path / "c" / "comfort.toml"  # it ignored it before
    assert resources.web_dir() == tmp_path / "w"


def installed_copy(tmp_path: Path, with_resources: bool) -> Path:
    """A site-packages holding ``twin`` as the wheel lays it out: the resolver, and
    (``with_resources``) config/ and web/ under twin/_resources/; no pyproject.toml."""
    site = tmp_path / "site-packages"
    package = site / "twin"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    shutil.copy(ROOT / "twin" / "resources.py", package)
    if with_resources:
        for name in ("config", "web"):
            shutil.copytree(ROOT / name, package / resources.PACKAGED / name)
    return site


def resolve_in(site: Path, cwd: Path) -> subprocess.CompletedProcess:
    code = ("from twin import resources\n"
            "print(resources.source_root())\n"
            "print(resources.config_dir())\n"
            "print(resources.web_dir())\n"
            "print(resources.shown(resources.config_dir() / 'server.toml'))\n")
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(site)}
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=60)


@pytest.mark.integration
def test_an_installed_package_reads_its_packaged_copies(tmp_path):
    site = installed_copy(tmp_path, with_resources=True)
    p = resolve_in(site, tmp_path)
    assert p.returncode == 0, p.stderr
    packaged = site / "twin" / resources.PACKAGED
    assert p.stdout.splitlines() == ["None", str(packaged / "config"), str(packaged / "web"),
                                     "config/server.toml"]


@pytest.mark.integration
def test_an_installed_package_without_its_copies_says_what_is_missing(tmp_path):
    p = resolve_in(installed_copy(tmp_path, with_resources=False), tmp_path)
    assert p.returncode == 1
    assert "no config/ folder" in p.stderr and "TWIN_CONFIG_DIR" in p.stderr


def test_version_is_the_installed_distribution(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out == f"twin {project_version()}\n"
    assert importlib.metadata.version("multi-twin") == twin.__version__ == project_version()
