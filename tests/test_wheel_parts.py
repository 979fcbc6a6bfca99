"""tools/split_wheel.sh and tools/join_wheels.sh: a wheel too large for one device call is cut
into parts and joined on the GPU machine only when every part arrived (docs/warp.md)."""
import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NAME = "fake_pkg-1.0-py3-none-any.whl"

pytestmark = pytest.mark.skipif(shutil.which("split") is None or shutil.which("sha256sum") is None,
                                reason="needs coreutils split and sha256sum")


def _split(wheel_dir: Path, mib: int = 1) -> subprocess.CompletedProcess:
    env = dict(os.environ, KB_WHEEL_DIR=str(wheel_dir), KB_PART_MIB=str(mib))
    return subprocess.run(["bash", str(ROOT / "tools/split_wheel.sh")], env=env, capture_output=True, text=True,
                          check=True)


def _join(wheel_dir: Path) -> str:
    return subprocess.run(["bash", str(ROOT / "tools/join_wheels.sh"), str(wheel_dir)], capture_output=True,
                          text=True, check=True).stdout


@pytest.fixture
def split_dir(tmp_path):
    data = os.urandom(2 * 1048576 + 12345)  # 2.01 MiB: three parts of 1 MiB
    (tmp_path / NAME).write_bytes(data)
    (tmp_path / "small-1.0-py3-none-any.whl").write_bytes(b"x" * 100)  # under the part size: left alone
    _split(tmp_path)
    return tmp_path, hashlib.sha256(data).hexdigest()


def test_split_moves_the_big_wheel_aside_and_cuts_it(split_dir):
    d, _ = split_dir
    parts = sorted(p.name for p in (d / "parts").glob(f"{NAME}.part-*"))
    assert parts == [f"{NAME}.part-00", f"{NAME}.part-01", f"{NAME}.part-02"]
    assert not (d / NAME).exists() and (d / "big" / NAME).exists()
    assert (d / "small-1.0-py3-none-any.whl").exists() and not list((d / "parts").glob("small*"))


def test_join_restores_the_wheel_bit_for_bit(split_dir):
    d, digest = split_dir
    out = _join(d)
    assert f"joined {d}/{NAME} from 3 parts" in out
    assert hashlib.sha256((d / NAME).read_bytes()).hexdigest() == digest
    assert _join(d) == ""  # already joined and intact: nothing to do


def test_join_refuses_a_missing_part_and_names_those_there(split_dir):
    d, _ = split_dir
    (d / "parts" / f"{NAME}.part-01").unlink()
    out = _join(d)
    assert f"NOT joined: {d}/{NAME}" in out and f"{NAME}.part-00 {NAME}.part-02" in out
    assert not (d / NAME).exists()


def test_join_replaces_a_corrupt_earlier_join(split_dir):
    d, digest = split_dir
    (d / NAME).write_bytes(b"truncated")
    assert "joined" in _join(d)
    assert hashlib.sha256((d / NAME).read_bytes()).hexdigest() == digest
