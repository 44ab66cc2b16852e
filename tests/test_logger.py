"""The chunked run log: round trip, chunking by sim time, schema errors, and a SIGKILL mid-run."""

from __future__ import annotations

import math
import mmap
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vsdemo.logger import ChunkedLogWriter, chunk_name, read_log

ROOT = Path(__file__).resolve().parents[1]
DT_S = 0.005


def _row(k: int) -> dict:
    return {
        "q": np.arange(5.0) + k,
        "tasks.gaze.error": np.array([0.1, -0.2]) * k,
        "features.target.px": np.array([np.nan, 3.0]) if k % 3 == 0 else np.array([1.0, 2.0]),
        "qp.ok": k % 2 == 0,
        "qp.solve_ms": 0.25 * k,
        "frames": k,
        "constraints.visibility.active": np.array([k % 2 == 0, True, False]),
        "M": np.full((2, 3), float(k), dtype=np.float32),
        # np.savez(file, **columns) would clash with these two; the writer must not.
        "file": 1.0,
        "allow_pickle": 2.0,
    }


def test_round_trip_dotted_names_bool_and_array_columns(tmp_path):
    with ChunkedLogWriter(tmp_path / "log") as w:
        for k in range(450):
            w.append(k * DT_S, _row(k))
    log = read_log(tmp_path / "log")
    n = 450
    assert set(log) == {"t", *_row(0)}
    np.testing.assert_allclose(log["t"], np.arange(n) * DT_S)
    assert log["q"].shape == (n, 5) and log["q"].dtype == np.float64
    np.testing.assert_array_equal(log["tasks.gaze.error"][7], np.array([0.1, -0.2]) * 7)  # bit-exact
    assert np.isnan(log["features.target.px"][3, 0]) and log["features.target.px"][4, 0] == 1.0
    assert log["qp.ok"].dtype == np.bool_ and log["qp.ok"].shape == (n,) and log["qp.ok"][:4].tolist() == [True, False, True, False]
    assert log["frames"].dtype == np.int64 and log["frames"][-1] == n - 1
    assert log["constraints.visibility.active"].dtype == np.bool_ and log["constraints.visibility.active"].shape == (n, 3)
    assert log["M"].dtype == np.float32 and log["M"].shape == (n, 2, 3) and log["M"][9, 1, 2] == 9.0
    assert log["file"].tolist() == [1.0] * n
    # Every chunk is a plain NPZ: np.load alone gives the dotted names back.
    with np.load(tmp_path / "log" / chunk_name(0)) as npz:
        assert "tasks.gaze.error" in npz.files and "constraints.visibility.active" in npz.files
        assert npz["tasks.gaze.error"].shape == (200, 2)


def test_values_are_copied_on_append(tmp_path):
    q = np.zeros(3)
    with ChunkedLogWriter(tmp_path) as w:
        for k in range(3):
            q[:] = k  # the caller reuses its buffer, as pinocchio does
            w.append(k * DT_S, {"q": q})
    assert read_log(tmp_path)["q"][:, 0].tolist() == [0.0, 1.0, 2.0]


def test_chunks_by_sim_time(tmp_path):
    w = ChunkedLogWriter(tmp_path, flush_every_s=1.0)
    t = 0.0
    for k in range(500):  # 2.5 s at 200 Hz; t accumulated, so boundaries carry rounding error
        w.append(t, {"x": float(k)})
        t += DT_S
        written = sorted(p.name for p in tmp_path.iterdir())
        if k == 399:  # t = 1.995 s: the second chunk waits for the row that reaches 2 s
            assert written == [chunk_name(0)]
        if k == 400:
            assert written == [chunk_name(0), chunk_name(1)]
    w.close()
    w.close()  # harmless
    sizes = []
    for i in range(3):
        with np.load(tmp_path / chunk_name(i)) as npz:
            sizes.append(len(npz["t"]))
            assert math.isclose(npz["t"][0], float(i), abs_tol=1e-9)  # a chunk = [t0, t0 + 1 s)
    assert sizes == [200, 200, 100]
    assert w.chunks_written == 3 and w.rows_written == 500
    with pytest.raises(ValueError, match="closed"):
        w.append(3.0, {"x": 0.0})


def test_flush_writes_pending_rows_and_nothing_when_empty(tmp_path):
    w = ChunkedLogWriter(tmp_path, flush_every_s=10.0)
    w.flush()
    assert not list(tmp_path.iterdir())
    w.append(0.0, {"x": 1.0})
    w.flush()
    w.flush()
    assert [p.name for p in tmp_path.iterdir()] == [chunk_name(0)]
    w.append(0.005, {"x": 2.0})
    w.close()
    assert read_log(tmp_path)["x"].tolist() == [1.0, 2.0]


@pytest.mark.parametrize(
    "bad_row, message",
    [
        ({"q": np.zeros(3)}, "missing column.*'qp.ok'"),
        ({"q": np.zeros(3), "qp.ok": True, "extra.col": 1.0}, "unexpected column.*'extra.col'"),
        ({"q": np.zeros(4), "qp.ok": True}, "column 'q': shape \\(4,\\)"),
        ({"q": np.zeros((3, 1)), "qp.ok": True}, "column 'q': shape"),
        ({"q": np.zeros(3), "qp.ok": 0.5}, "column 'qp.ok': a float64 value"),
        ({"q": np.zeros(3, dtype=complex), "qp.ok": True}, "column 'q': a complex128 value"),
    ],
)
def test_schema_mismatch_names_the_column(tmp_path, bad_row, message):
    w = ChunkedLogWriter(tmp_path)
    w.append(0.0, {"q": np.zeros(3), "qp.ok": True})
    with pytest.raises(ValueError, match=message):
        w.append(0.005, bad_row)
    w.append(0.01, {"q": np.ones(3, dtype=np.float32), "qp.ok": np.bool_(False)})  # casts that fit
    w.close()
    assert read_log(tmp_path)["q"].shape == (2, 3)


@pytest.mark.parametrize(
    "first_row, message",
    [
        ({"t": 1.0}, "'t' is reserved"),
        ({"a b": 1.0}, "column 'a b'"),
        ({"name": "text"}, "column 'name': only bool, int and float"),
        ({"obj": np.array([None])}, "column 'obj'"),
    ],
)
def test_bad_first_row(tmp_path, first_row, message):
    with pytest.raises(ValueError, match=message):
        ChunkedLogWriter(tmp_path).append(0.0, first_row)


def test_time_must_be_finite_and_not_go_back(tmp_path):
    w = ChunkedLogWriter(tmp_path)
    w.append(1.0, {"x": 0.0})
    with pytest.raises(ValueError, match="backwards"):
        w.append(0.5, {"x": 0.0})
    with pytest.raises(ValueError, match="finite"):
        w.append(math.nan, {"x": 0.0})


def test_read_log_errors_and_temp_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_log(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="no chunk"):
        read_log(tmp_path)
    with ChunkedLogWriter(tmp_path, flush_every_s=0.01) as w:
        for k in range(6):
            w.append(k * DT_S, {"x": float(k)})
    # A leftover temp file of an interrupted write is ignored, even a garbage one.
    (tmp_path / f".{chunk_name(3)}.123.tmp").write_bytes(b"PK\x03\x04 half a zip")
    assert read_log(tmp_path)["x"].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    with pytest.raises(FileExistsError, match="already holds 3 log chunk"):
        ChunkedLogWriter(tmp_path)
    (tmp_path / chunk_name(2)).write_text("not a log\n")  # damaged by hand: named as what it is
    with pytest.raises(ValueError, match="chunk_000002.npz is unreadable: not an NPZ .zip. archive, truncated or corrupt$"):
        read_log(tmp_path)
    (tmp_path / chunk_name(1)).unlink()
    with pytest.raises(ValueError, match="chunk_000001.npz is missing"):
        read_log(tmp_path)


# A writer loop that never ends on its own: 200 Hz rows with a 32 kB column (so that writing a
# chunk takes long enough to be caught in the act), the sim time of the last appended row
# published in an 8-byte shared file.
CHILD = r"""
import mmap, struct, sys, time
import numpy as np
from vsdemo.logger import ChunkedLogWriter
with open(sys.argv[2], "r+b") as f:
    progress = mmap.mmap(f.fileno(), 8)
w = ChunkedLogWriter(sys.argv[1], flush_every_s=1.0)
k = 0
while True:
    t = k * 0.005
    w.append(t, {"big": np.full(4000, t), "tasks.gaze.error": np.array([t, -t]), "qp.ok": k % 2 == 0})
    progress[:8] = struct.pack("d", t)
    k += 1
    time.sleep(0.0005)
"""


def test_sigkill_mid_run_leaves_a_readable_log(tmp_path):
    log_dir, progress_file = tmp_path / "log", tmp_path / "progress.bin"
    progress_file.write_bytes(struct.pack("d", -1.0))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(log_dir), str(progress_file)], cwd=ROOT, env=env)
    caught_writing = False
    try:
        with open(progress_file, "rb") as f:
            progress = mmap.mmap(f.fileno(), 8, access=mmap.ACCESS_READ)

            def sim_t() -> float:
                return struct.unpack("d", progress[:8])[0]

            deadline = time.monotonic() + 20.0
            while sim_t() < 2.2:  # two chunks complete
                assert proc.poll() is None, "writer child died"
                assert time.monotonic() < deadline, "writer child too slow"
                time.sleep(0.005)
            # Kill it while it writes the next chunk (a temp file exists): polled without a
            # pause, so that the write's window is not missed.
            deadline = time.monotonic() + 20.0
            while not caught_writing and time.monotonic() < deadline:
                caught_writing = any(p.name.endswith(".tmp") for p in log_dir.iterdir())
            assert caught_writing, "the writer child was never seen writing a chunk"
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
            t_kill = sim_t()  # the last row appended before the kill
            progress.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL

    finals = sorted(p for p in log_dir.iterdir() if p.name.startswith("chunk_"))
    assert len(finals) >= 2
    for path in finals:  # no final name holds a partial file
        with np.load(path) as npz:
            assert set(npz.files) == {"t", "big", "tasks.gaze.error", "qp.ok"}
            for name in npz.files:
                assert len(npz[name]) == len(npz["t"])
    log = read_log(log_dir)
    n = len(log["t"])
    np.testing.assert_allclose(log["t"], np.arange(n) * DT_S, atol=1e-12)  # no row lost or doubled
    np.testing.assert_array_equal(log["big"][:, -1], log["t"])
    assert log["t"][-1] >= 1.0
    # At most the last flush interval (plus the row being appended) is lost.
    assert log["t"][-1] >= t_kill - 1.0 - DT_S - 1e-9, (log["t"][-1], t_kill, caught_writing)
