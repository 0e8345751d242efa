"""The set-up script as a new machine meets it: fake dpkg-query/apt-get/sudo/id on PATH.

The PATH holds only the fakes and the few real tools the script needs, so a real
sudo or apt-get on the machine running the tests can never be reached.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "system-deps.sh"
PACKAGES = ["libusb-1.0-0", "libosmesa6"]


def _fake(bin_dir: Path, name: str, body: str) -> None:
    path = bin_dir / name
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(0o755)


def run_setup(tmp_path: Path, *, uid: int, sudo: bool, installed: bool = False,
              apt_rc: int = 0) -> tuple[subprocess.CompletedProcess, list[str]]:
    """Run system-deps.sh with fakes; returns the process and the logged commands.

    Each logged line is `<tool> DEBIAN_FRONTEND=<value> <args>`, so the log shows
    who ran apt-get (through sudo or directly) and with which environment.
    """
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    log = tmp_path / "calls.log"
    for tool in ("grep", "env", "cat"):
        os.symlink(shutil.which(tool), bin_dir / tool)
    status = "install ok installed" if installed else "unknown ok not-installed"
    _fake(bin_dir, "dpkg-query", f'printf "%s" "{status}"\n')
    _fake(bin_dir, "id", f'[ "$1" = "-u" ] && echo {uid} && exit 0\nexit 1\n')
    _fake(bin_dir, "apt-get",
          f'echo "apt-get DEBIAN_FRONTEND=${{DEBIAN_FRONTEND:-}} $*" >> "{log}"\n'
          f"exit {apt_rc}\n")
    if sudo:
        _fake(bin_dir, "sudo", f'echo "sudo $*" >> "{log}"\nexec "$@"\n')
    bash = shutil.which("bash")
    proc = subprocess.run([bash, str(SCRIPT)], env={"PATH": str(bin_dir)},
                          capture_output=True, text=True, timeout=30)
    calls = log.read_text().splitlines() if log.exists() else []
    return proc, calls


def test_root_installs_with_apt_get_directly(tmp_path):
    proc, calls = run_setup(tmp_path, uid=0, sudo=False)
    assert proc.returncode == 0, proc.stderr
    assert calls == [
        "apt-get DEBIAN_FRONTEND= update -qq",
        f"apt-get DEBIAN_FRONTEND=noninteractive install -y -qq {' '.join(PACKAGES)}",
    ]


def test_root_does_not_use_sudo_even_when_present(tmp_path):
    proc, calls = run_setup(tmp_path, uid=0, sudo=True)
    assert proc.returncode == 0, proc.stderr
    assert not any(c.startswith("sudo") for c in calls), calls
    assert calls[-1].startswith("apt-get DEBIAN_FRONTEND=noninteractive install")


def test_user_with_sudo_installs_through_sudo(tmp_path):
    proc, calls = run_setup(tmp_path, uid=1000, sudo=True)
    assert proc.returncode == 0, proc.stderr
    pkgs = " ".join(PACKAGES)
    assert calls == [
        "sudo apt-get update -qq",
        "apt-get DEBIAN_FRONTEND= update -qq",
        f"sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq {pkgs}",
        f"apt-get DEBIAN_FRONTEND=noninteractive install -y -qq {pkgs}",
    ]


def test_user_without_sudo_stops_with_the_command_to_run(tmp_path):
    proc, calls = run_setup(tmp_path, uid=1000, sudo=False)
    assert proc.returncode == 1
    assert calls == []
    assert "no sudo" in proc.stderr
    assert f"apt-get install -y {' '.join(PACKAGES)}" in proc.stderr


def test_installed_packages_issue_no_command(tmp_path):
    proc, calls = run_setup(tmp_path, uid=1000, sudo=False, installed=True)
    assert proc.returncode == 0, proc.stderr
    assert calls == []
    assert proc.stdout == ""


@pytest.mark.parametrize("uid,sudo", [(0, False), (1000, True)])
def test_failing_apt_get_is_reported(tmp_path, uid, sudo):
    proc, calls = run_setup(tmp_path, uid=uid, sudo=sudo, apt_rc=100)
    assert proc.returncode == 1
    assert "could not install" in proc.stderr
    assert len(calls) >= 1


def _pins(path: Path) -> dict[str, str]:
    pins = {}
    for line in path.read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[name.lower().replace("_", "-")] = version
    return pins


def test_pyproject_declares_every_pinned_requirement_and_admits_its_pin():
    """`pip install -e .` resolves what `make venv` installs: every pin of
    requirements.txt is declared in pyproject.toml with a range that admits it."""
    import tomllib

    from packaging.requirements import Requirement

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = {}
    for spec in project["dependencies"] + sum(project["optional-dependencies"].values(), []):
        req = Requirement(spec)
        declared[req.name.lower().replace("_", "-")] = req
    pins = _pins(ROOT / "requirements.txt")
    missing = sorted(set(pins) - set(declared))
    assert not missing, f"pinned in requirements.txt but not declared in pyproject.toml: {missing}"
    for name, version in pins.items():
        assert declared[name].specifier.contains(version, prereleases=True), (
            f"pyproject.toml's {declared[name]} excludes the tested pin {name}=={version}")
    assert str(declared["torch"].specifier) == "==2.13.0"
