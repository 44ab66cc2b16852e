"""The run's time-series log: one row per control tick, written to disk in chunks as it runs.

Format: a folder of NPZ chunks ``chunk_000000.npz``, ``chunk_000001.npz``, ... Why NPZ:
numpy-native (``np.load`` reads a chunk, :func:`read_log` the whole run), no extra dependency,
and every chunk is a complete, self-contained file holding every column for its rows. A chunk
is written when sim time has advanced by ``flush_every_s`` since its first row, to a temp file
in the same folder then renamed (``os.replace``, atomic): a crash or a SIGKILL at any moment
loses at most the last ``flush_every_s`` of sim time, and a file under a final chunk name is
never half written. Chunks are stored uncompressed: writing one (fsync included) costs
~1.5 ms inside the control loop; zlib would add ~5 ms and gain little on float data. A 200 Hz
run of ~120 floats a row takes ~0.2 MB per second. pandas is not needed, but reads a column as
``pd.DataFrame(read_log(d)['com_m'])``.

Columns (the first row fixes names, shapes and dtypes; :func:`read_log` returns each column
as an array of shape (N, *shape)). Names say frame and unit; dots group them:

    t                           [s] sim time of the tick (added by the writer, float64)
    q, v                        (nq,), (nv,) the sensors' configuration and velocity (encoders and
                                the base estimate; the controller's own differ by a modelling
                                error, and in position mode are its joint references)
    base_pose                   (7,) base position xyz [m] + quaternion xyzw, world
    com_m                       (3,) the controller's CoM, world [m]
    com_true_m                  (3,) the simulator's CoM, world [m]
    forces_N                    (3·n_points,) contact forces [N], world, x y z per point
    qp.ok                       bool, the QP solved (False: the fallback command was used)
    qp.relaxed                  bool, the QP failed with the hard visibility bounds this tick and
                                was solved again with their slacks free
    qp.model_ms, qp.assembly_ms, qp.solve_ms, tick_ms
                                the controller tick's parts (model update, QP assembly, solve) and
                                the whole of it [ms]
    wall_s                      the loop's wall time since its start, to the end of this tick [s]
    camera.frame                bool, a camera image was processed this tick
    camera.image_age_ms         how old that image was when processed [ms]: 0 with the serial
                                camera; with lockstep the time since the previous frame (30 or
                                35 ms: whole 5 ms ticks between 30 Hz frames); NaN without a frame
    tasks.<name>.error          task error, task-dependent dim (gaze: (2,) normalized image
                                units e_x, e_y; hand: (6,) translation [m] then theta-u [rad])
    tasks.<name>.weight         the task's weight in the QP (eq. 32)
    features.<name>.px          (2,) pixel position (u, v) of the controller's estimate: measured in
                                a frame that saw it, predicted since otherwise, NaN when unknown
    features.<name>.visible     bool, seen in the last frame
    constraints.<name>.active   bool, a row of the constraint is in its interactive zone
    constraints.<name>.max_slack the largest of its slacks this tick (0 while the bounds hold)
    truth.<name>.*              ground truth for the metrics only (e.g. truth.fov.inside_px: each
                                feature's distance inside the image's edges [px], from the true pose)

Column names: letters, digits, ``_``, ``-`` and ``.``; 't' is reserved.
"""

from __future__ import annotations

import math
import os
import re
import zipfile
from pathlib import Path

import numpy as np

CHUNK_PATTERN = re.compile(r"chunk_(\d{6,})\.npz")
_NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*")
_ALLOWED_KINDS = "biuf"  # bool, signed/unsigned int, float
_TIME_EPS_S = 1e-9  # t = k*dt accumulates rounding; a chunk boundary must not slip one tick


def chunk_name(index: int) -> str:
    return f"chunk_{index:06d}.npz"


class ChunkedLogWriter:
    """Append rows (``append(t, row)``); a chunk file is written every ``flush_every_s`` of sim
    time, and by :meth:`flush` / :meth:`close` (also a context manager).

    A chunk holds the rows whose t lies in [t_first, t_first + flush_every_s): the row that
    reaches the boundary starts the next chunk. Values are copied on append (callers may reuse
    their arrays). ``log_dir`` is created; it must not already hold chunks.
    """

    def __init__(self, log_dir: Path, flush_every_s: float = 1.0):
        if not (isinstance(flush_every_s, (int, float)) and math.isfinite(flush_every_s) and flush_every_s >= 0):
            raise ValueError(f"flush_every_s must be a finite number >= 0, got {flush_every_s!r}")
        self.log_dir = Path(log_dir)
        self.flush_every_s = float(flush_every_s)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        existing = _chunk_files(self.log_dir)
        if existing:
            raise FileExistsError(f"{self.log_dir}: already holds {len(existing)} log chunk(s); use a new folder")
        self._schema: dict[str, tuple[tuple[int, ...], np.dtype]] | None = None
        self._keys: frozenset[str] = frozenset()
        self._t: list[float] = []
        self._rows: dict[str, list[np.ndarray]] = {}
        self._t_last = -math.inf
        self._closed = False
        self.chunks_written = 0
        self.rows_written = 0

    # --- schema ------------------------------------------------------------------------------
    @property
    def columns(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """name -> (shape, dtype) of each column, 't' excluded; empty before the first row."""
        return dict(self._schema or {})

    def _fix_schema(self, row: dict) -> None:
        schema = {}
        for name, value in row.items():
            if not isinstance(name, str) or not _NAME_PATTERN.fullmatch(name):
                raise ValueError(f"column {name!r}: names are letters, digits, '_', '-' and '.'")
            if name == "t":
                raise ValueError("column 't' is reserved (sim time is the first argument of append)")
            arr = np.asarray(value)
            if arr.dtype.kind not in _ALLOWED_KINDS:
                raise ValueError(f"column {name!r}: only bool, int and float values are logged, got {arr.dtype}")
            schema[name] = (arr.shape, arr.dtype)
        self._schema = schema
        self._keys = frozenset(schema)
        self._rows = {name: [] for name in schema}

    def _check_keys(self, row: dict) -> None:
        missing = sorted(self._keys - row.keys())
        extra = sorted(str(k) for k in row.keys() - self._keys)
        parts = ([f"missing column(s) {', '.join(map(repr, missing))}"] if missing else []) + (
            [f"unexpected column(s) {', '.join(map(repr, extra))}"] if extra else []
        )
        raise ValueError("log row does not match the first row's columns: " + "; ".join(parts))

    # --- rows ----------------------------------------------------------------------------------
    def append(self, t: float, row: dict) -> None:
        """Add one row at sim time t [s] (non-decreasing). Raises ValueError on a schema mismatch."""
        if self._closed:
            raise ValueError(f"log {self.log_dir} is closed")
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"log time must be finite, got {t}")
        if t < self._t_last:
            raise ValueError(f"log time went backwards: {t} s after {self._t_last} s")
        if self._schema is None:
            self._fix_schema(row)
        elif row.keys() != self._keys:
            self._check_keys(row)
        converted = {}
        for name, (shape, dtype) in self._schema.items():
            arr = np.asarray(row[name])
            if arr.shape != shape:
                raise ValueError(f"column {name!r}: shape {arr.shape}, the first row had {shape}")
            if arr.dtype != dtype and not np.can_cast(arr.dtype, dtype, casting="same_kind"):
                raise ValueError(f"column {name!r}: a {arr.dtype} value does not fit the {dtype} column")
            converted[name] = np.array(arr, dtype=dtype)  # a copy
        if self._t and t - self._t[0] >= self.flush_every_s - _TIME_EPS_S:
            self.flush()
        self._t.append(t)
        for name, arr in converted.items():
            self._rows[name].append(arr)
        self._t_last = t

    def flush(self) -> None:
        """Write the pending rows as the next chunk (nothing when there are none)."""
        if not self._t:
            return
        arrays = {"t": np.asarray(self._t, dtype=np.float64)}
        for name, (shape, dtype) in self._schema.items():
            arrays[name] = np.stack(self._rows[name]).astype(dtype, copy=False).reshape((len(self._t), *shape))
        _write_npz_atomic(self.log_dir / chunk_name(self.chunks_written), arrays)
        self.chunks_written += 1
        self.rows_written += len(self._t)
        self._t = []
        self._rows = {name: [] for name in self._schema}

    def close(self) -> None:
        """Flush; later appends raise. Closing twice is harmless."""
        if not self._closed:
            self.flush()
            self._closed = True

    def __enter__(self) -> "ChunkedLogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _write_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """An NPZ (a zip of ``<name>.npy`` members, what np.savez writes) built with zipfile so any
    column name is allowed (np.savez's keyword arguments would clash with 'file' or
    'allow_pickle'); temp file in the same folder, fsync, then rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            with zipfile.ZipFile(f, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
                for name, arr in arrays.items():
                    with zf.open(name + ".npy", mode="w", force_zip64=True) as member:
                        np.lib.format.write_array(member, np.ascontiguousarray(arr), allow_pickle=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _chunk_files(log_dir: Path) -> list[tuple[int, Path]]:
    found = []
    for p in log_dir.iterdir():
        m = CHUNK_PATTERN.fullmatch(p.name)
        if m and p.is_file():
            found.append((int(m.group(1)), p))
    return sorted(found)


def read_log(log_dir: Path) -> dict[str, np.ndarray]:
    """All chunks of ``log_dir`` concatenated in order: name -> (N, *shape) array, 't' included.

    Temp files (an interrupted write) are ignored. Raises FileNotFoundError when there is no
    chunk, ValueError when a chunk is missing, unreadable or has other columns than the first.
    """
    log_dir = Path(log_dir)
    if not log_dir.is_dir():
        raise FileNotFoundError(f"log folder {log_dir} does not exist")
    chunks = _chunk_files(log_dir)
    if not chunks:
        raise FileNotFoundError(f"log folder {log_dir} holds no chunk_*.npz file")
    for expected, (index, path) in enumerate(chunks):
        if index != expected:
            raise ValueError(f"log folder {log_dir}: {chunk_name(expected)} is missing (found {path.name})")
    parts: dict[str, list[np.ndarray]] = {}
    for index, path in chunks:
        if not zipfile.is_zipfile(path):  # (np.load would guess a pickle and say so)
            raise ValueError(f"log chunk {path} is unreadable: not an NPZ (zip) archive, truncated or corrupt")
        try:
            with np.load(path, allow_pickle=False) as npz:
                data = {name: npz[name] for name in npz.files}
        except Exception as exc:  # a damaged file (not produced by the atomic writer)
            raise ValueError(f"log chunk {path} is unreadable: {type(exc).__name__}: {exc}") from None
        if not parts:
            parts = {name: [] for name in data}
        elif data.keys() != parts.keys():
            raise ValueError(f"log chunk {path.name}: columns differ from {chunk_name(0)}'s")
        for name, arr in data.items():
            if parts[name] and arr.shape[1:] != parts[name][0].shape[1:]:
                raise ValueError(f"log chunk {path.name}: column {name!r} has shape {arr.shape[1:]}, "
                                 f"{chunk_name(0)} has {parts[name][0].shape[1:]}")
            parts[name].append(arr)
    return {name: np.concatenate(arrs, axis=0) for name, arrs in parts.items()}
