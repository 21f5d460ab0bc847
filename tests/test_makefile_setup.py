"""`make setup` on a stock Debian image: without ensurepip (the package python3.X-venv) it installs that package
before `python3 -m venv`, the way it installs libusb.  Run against stub commands (python3, apt-get, ldconfig, ...)
that record what they are asked to do; nothing is installed."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# ensurepip is importable once the stub apt-get has "installed" python3.11-venv
PYTHON = """#!/bin/sh
echo "python $*" >> "$STATE/calls.log"
case "$*" in
  *"import ensurepip"*) test -f "$STATE/venv-package" ;;
  *"sys.version_info"*) echo 3.11 ;;
  "-m venv "*) test -f "$STATE/venv-package" || exit 1; mkdir -p "$3/bin" && cp "$0" "$3/bin/python" ;;
esac
"""
APT_GET = """#!/bin/sh
echo "apt-get $*" >> "$STATE/calls.log"
case "$*" in *python3.11-venv*) touch "$STATE/venv-package" ;; esac
"""
STUBS = {
    "python3": PYTHON,
    "apt-get": APT_GET,
    "sudo": '#!/bin/sh\nexec "$@"\n',
    "ldconfig": '#!/bin/sh\necho "libusb-1.0.so.0 (libc6,x86-64) => /lib/libusb-1.0.so.0"\n',
    "chromium": "#!/bin/sh\nexit 0\n",
    "npm": "#!/bin/sh\nexit 1\n",
}


def _setup(tmp_path: Path, *, ensurepip: bool) -> list[str]:
    stubs = tmp_path / "bin"
    stubs.mkdir()
    for name, text in STUBS.items():
        (stubs / name).write_text(text)
        (stubs / name).chmod(0o755)
    state = tmp_path / "state"
    state.mkdir()
    if ensurepip:
        (state / "venv-package").touch()
    env = {**os.environ, "PATH": f"{stubs}:{os.environ['PATH']}", "STATE": str(state)}
    result = subprocess.run(["make", "-C", str(REPO), "setup", f"VENV={tmp_path / 'venv'}",
                             f"PYTHON={stubs / 'python3'}"], env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "venv" / ".installed").is_file()
    return (state / "calls.log").read_text().splitlines()


@pytest.mark.skipif(shutil.which("make") is None, reason="needs GNU make")
def test_setup_installs_python3_venv_when_ensurepip_is_missing(tmp_path):
    calls = _setup(tmp_path, ensurepip=False)
    install = calls.index("apt-get install -y -qq python3.11-venv")
    venv = next(i for i, c in enumerate(calls) if c.startswith(f"python -m venv {tmp_path / 'venv'}"))
    assert install < venv


@pytest.mark.skipif(shutil.which("make") is None, reason="needs GNU make")
def test_setup_leaves_apt_alone_when_venv_works(tmp_path):
    calls = _setup(tmp_path, ensurepip=True)
    assert not [c for c in calls if c.startswith("apt-get")]
