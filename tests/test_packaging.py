"""A fresh machine: the lock, the system-package step, the wheel and the open3d import error.

The README's two commands (`make demo`, `make test`) must be the whole set-up: these tests
check the pieces they rely on, each against the real tool (pip, the dynamic loader, dpkg).
"""

from __future__ import annotations

import importlib.metadata
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"
SYSDEPS = ROOT / "scripts" / "sysdeps.sh"
sys.path.insert(0, str(ROOT / "scripts"))
from lockdiff import locked_versions  # noqa: E402

PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
#: set by `make test-latest`, which runs the suite against unpinned releases
UNLOCKED = bool(os.environ.get("ASSISTDLO_UNLOCKED"))


def _requirements() -> list[Requirement]:
    project = PYPROJECT["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    reqs += [Requirement(r) for r in project["optional-dependencies"]["test"]]
    return [r for r in reqs if r.marker is None or r.marker.evaluate()]


def test_every_package_of_the_tree_is_listed_and_shipped():
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for p in (ROOT / "assistdlo").rglob("__init__.py")}
    assert found | {"assistdlo.data"} == listed
    assert (ROOT / "data" / "__init__.py").is_file()
    assert PYPROJECT["tool"]["setuptools"]["package-dir"] == {"assistdlo.data": "data"}


def test_lock_pins_every_requirement_within_its_range_with_hashes():
    pins = locked_versions(LOCK)
    for req in _requirements():
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is not in requirements.lock: run make lock"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"requirements.lock pins {req.name}=={pins[name]}, outside pyproject's {req.specifier}")
    text = LOCK.read_text(encoding="utf-8")
    pinned_lines = [ln for ln in text.splitlines() if "==" in ln and not ln.startswith("#")]
    assert len(pinned_lines) > 50
    # every pin carries at least one hash, so pip installs it in --require-hashes mode
    blocks = text.split("\n    # via")
    assert all("--hash=sha256:" in b for b in blocks[:-1] if "==" in b)
    assert "make lock" in text.splitlines()[1]


@pytest.mark.skipif(UNLOCKED, reason="make test-latest runs unpinned on purpose")
def test_the_running_environment_is_the_lock():
    # `make test` installs from the lock: what CI tests is exactly what a user gets
    pins = locked_versions(LOCK)
    off = {}
    for name, version in pins.items():
        try:
            installed = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            off[name] = (version, None)
            continue
        if installed != version:
            off[name] = (version, installed)
    assert not off, f"installed packages differ from requirements.lock (locked, installed): {off}"


def test_makefile_checks_system_packages_before_any_python_install():
    out = subprocess.run(["make", "-n", "-B", "-C", str(ROOT), "demo", "VENV=/nonexistent-venv"],
                         capture_output=True, text=True, check=True).stdout.splitlines()
    sysdeps = next(i for i, line in enumerate(out) if "scripts/sysdeps.sh" in line)
    venv = next(i for i, line in enumerate(out) if "-m venv" in line)
    lock = next(i for i, line in enumerate(out) if "--require-hashes -r requirements.lock" in line)
    assert sysdeps < venv < lock
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "make test" in ci


@pytest.fixture
def open_dir():
    """A folder the unprivileged user can read (pytest's tmp_path is private to root)."""
    path = Path(tempfile.mkdtemp(prefix="assistdlo-sysdeps-"))
    path.chmod(0o755)
    yield path
    shutil.rmtree(path)


def _package_list(folder: Path, required: list[str], optional: list[str]) -> Path:
    path = folder / "apt.txt"
    path.write_text("# [required]\n" + "".join(p + "\n" for p in required)
                    + "# [optional]\n" + "".join(p + "\n" for p in optional), encoding="utf-8")
    path.chmod(0o644)
    return path


def _as_nobody(*args: str) -> subprocess.CompletedProcess:
    if os.geteuid() != 0 or shutil.which("runuser") is None or shutil.which("dpkg-query") is None:
        pytest.skip("needs root, runuser and dpkg to run the script as an unprivileged user")
    return subprocess.run(["runuser", "-u", "nobody", "--", "bash", str(SYSDEPS), *args],
                          capture_output=True, text=True, timeout=60)


NO_SUCH = "assistdlo-no-such-package"


def test_sysdeps_without_root_or_sudo_names_the_missing_packages_and_stops(open_dir):
    present = "libc6"  # installed on every Debian/Ubuntu system
    res = _as_nobody(str(_package_list(open_dir, [present, NO_SUCH], ["assistdlo-optional-x"])))
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1
    assert f"missing system packages: {NO_SUCH} assistdlo-optional-x" in lines[0]
    assert "sudo make sysdeps" in lines[0] and present not in lines[0]


def test_sysdeps_missing_optional_packages_only_is_a_note(open_dir):
    res = _as_nobody(str(_package_list(open_dir, ["libc6"], [NO_SUCH])))
    assert res.returncode == 0
    assert "optional" in res.stderr and NO_SUCH in res.stderr and "skip" in res.stderr


def test_sysdeps_check_installs_nothing_and_passes_when_all_present(tmp_path):
    if shutil.which("dpkg-query") is None:
        pytest.skip("not a Debian/Ubuntu system")
    res = subprocess.run(["bash", str(SYSDEPS), "--check", str(_package_list(tmp_path, ["libc6"], []))],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stderr == ""
    res = subprocess.run(["bash", str(SYSDEPS), "--check", str(_package_list(tmp_path, [NO_SUCH], []))],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 1 and NO_SUCH in res.stderr


# -- the open3d import when libusb is missing -----------------------------------------------

#: a meta-path finder that fails the import of open3d as the dynamic loader does without libusb
_HIDE_LIBUSB = textwrap.dedent('''
    import sys
    class _NoLibusb:
        def find_spec(self, name, path=None, target=None):
            if name == "open3d" or name.startswith("open3d."):
                raise ImportError("libusb-1.0.so.0: cannot open shared object file: "
                                  "No such file or directory")
            return None
    sys.meta_path.insert(0, _NoLibusb())
''')

_MESSAGE = ("open3d cannot load the system library libusb-1.0.so.0: install the Debian/Ubuntu "
            "package libusb-1.0-0 with 'sudo make sysdeps'")


def _env_with_stub(tmp_path: Path) -> dict[str, str]:
    (tmp_path / "sitecustomize.py").write_text(_HIDE_LIBUSB, encoding="utf-8")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env.get("PYTHONPATH", "")])
    return env


def test_open3d_without_libusb_is_one_assistdlo_error(tmp_path):
    code = textwrap.dedent('''
        import numpy as np
        from assistdlo.errors import SystemLibraryMissing
        from assistdlo.perception.fusion import voxel_downsample
        try:
            voxel_downsample(np.zeros((4, 3)), 0.01)
        except SystemLibraryMissing as err:
            assert isinstance(err.__cause__, ImportError)
            print("ERR", err)
    ''')
    res = subprocess.run([sys.executable, "-c", code], env=_env_with_stub(tmp_path),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("ERR " + _MESSAGE)


@pytest.mark.slow
def test_cli_replay_without_libusb_prints_one_line(tmp_path):
    from assistdlo.ropes import data_dir

    cli = str(Path(sys.executable).with_name("assistdlo"))
    # --no-cache: a cached replay would not need open3d at all
    res = subprocess.run([cli, "replay", str(data_dir() / "samples" / "sample_trial.bag"),
                          "--no-cache", "--out", str(tmp_path / "out")],
                         env=_env_with_stub(tmp_path), capture_output=True, text=True, timeout=300)
    assert res.returncode == 2, res.stdout + res.stderr
    assert "Traceback" not in res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert _MESSAGE in line


def test_open3d_with_the_real_loader_failing_on_libusb(tmp_path):
    # the real dynamic loader: in a private mount namespace, /dev/null is bound over libusb
    import ctypes.util

    name = ctypes.util.find_library("usb-1.0")
    candidates = [Path(d) / name for d in ("/lib/x86_64-linux-gnu", "/usr/lib/x86_64-linux-gnu",
                                           "/lib/aarch64-linux-gnu", "/usr/lib/aarch64-linux-gnu")
                  if name] if name else []
    lib = next((p.resolve() for p in candidates if p.exists()), None)
    if os.geteuid() != 0 or shutil.which("unshare") is None or lib is None:
        pytest.skip("needs root, unshare and libusb to hide it from the loader")
    code = ("from assistdlo.sysdeps import open3d\n"
            "try:\n    open3d()\nexcept Exception as err:\n    print(type(err).__name__, err)\n")
    script = f"mount --bind /dev/null {lib} && exec {sys.executable} -c '{code}'"
    res = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", script],
                         capture_output=True, text=True, timeout=120)
    if "mount" in res.stderr and res.returncode != 0:
        pytest.skip(f"cannot make a private mount namespace here: {res.stderr.strip()}")
    assert res.stdout.startswith("SystemLibraryMissing open3d cannot load the system library "
                                 "libusb-1.0.so.0"), res.stdout + res.stderr


# -- a non-editable install ------------------------------------------------------------------

@pytest.mark.slow
def test_wheel_installs_into_a_fresh_venv_and_runs_the_demo(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                    "--no-index", "-w", str(dist), str(ROOT)], check=True, timeout=300,
                   capture_output=True, cwd=tmp_path)
    (wheel,) = dist.glob("assistdlo-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys._base_executable, "-m", "venv",
                    "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    # the dependencies come from this environment (a path entry: its editable finder of the
    # checkout is not loaded), AssistDLO itself only from the wheel
    here = [p for p in sys.path if p.endswith("-packages") and Path(p).is_dir()]
    Path(site, "deps.pth").write_text("\n".join(here) + "\n", encoding="utf-8")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
                    "--no-index", str(wheel)], check=True, timeout=300, capture_output=True)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ASSISTDLO_DATA")}
    where = subprocess.run([str(py), "-c", "import assistdlo, assistdlo.ropes as r; "
                            "print(assistdlo.__file__); print(r.data_dir())"],
                           cwd=work, env=env, check=True, capture_output=True, text=True).stdout
    pkg_file, data = where.split()
    assert pkg_file.startswith(site) and data.startswith(site), where
    res = subprocess.run([str(venv / "bin" / "assistdlo"), "demo", "--out", "reports",
                          "--only", "parameters", "--only", "replay"],
                         cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert (work / "reports" / "params.json").is_file()
    assert list((work / "reports" / "replay").glob("*.mcap"))
    names = subprocess.run([str(py), "-m", "zipfile", "-l", str(wheel)], check=True,
                           capture_output=True, text=True).stdout
    for shipped in ("assistdlo/data/ropes.toml", "assistdlo/data/topics.toml",
                    "assistdlo/data/samples/sample_trial.bag", "assistdlo/data/study/trials.csv"):
        assert shipped in names
    assert "__pycache__" not in names


@pytest.mark.slow
def test_online_sim_without_libosmesa_is_one_line(tmp_path):
    # the real loader: libOSMesa hidden in a private mount namespace; the render processes
    # report the failure to the parent, which prints one line (no child tracebacks)
    lib = next((p.resolve() for p in (Path("/usr/lib/x86_64-linux-gnu/libOSMesa.so.8"),
                                      Path("/usr/lib/aarch64-linux-gnu/libOSMesa.so.8")) if p.exists()),
               None)
    if os.geteuid() != 0 or shutil.which("unshare") is None or lib is None:
        pytest.skip("needs root, unshare and libOSMesa to hide it from the loader")
    cli = Path(sys.executable).with_name("assistdlo")
    script = (f"mount --bind /dev/null {lib} && MUJOCO_GL=osmesa exec {cli} online --sim "
              "--duration 0.5 --no-record")
    res = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", script],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    if "mount" in res.stderr and res.returncode not in (1, 2):
        pytest.skip(f"cannot make a private mount namespace here: {res.stderr.strip()}")
    assert res.returncode == 2, res.stdout + res.stderr
    assert "Traceback" not in res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert "cannot load the system library libOSMesa.so" in line and "make sysdeps" in line
