"""The run file (HDF5, DESIGN.md "Run"): written as the run goes, flushed per block.

While running, the file is in HDF5 SWMR mode: every dataset is created up front and grown per
block, so a reader (or the next process after a crash) always finds a consistent file holding
every block flushed so far. Closing re-opens it briefly to set ``status`` (complete | aborted)
and ``status_reason``. A file whose writer died without closing still says ``running``;
``read_run`` reports it as aborted, naming the writer's pid.

Every HDF5 1.10+ tool reads it: it is written with the library version bounds
``LIBVER = ("v110", "v110")``, the lowest that allow SWMR (recorded in the ``hdf5_libver``
attribute), never ``"latest"``. Each stream carries ``units`` and ``description`` attributes
(``/schedule`` also ``columns``), and ``status`` is a variable-length str at every stage.

A run file holds no NaN or inf: a window without any truth (no light in the field during it)
has its ``/truth`` row stored as (0, 0) with ``/truth_valid`` False, as an invalid centroid is
stored as (0, 0) with ``/valid`` False.
"""

from __future__ import annotations

import errno
import os
import re
import socket
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from dmdbench.contracts.files import OutputClaim, held_claim
from dmdbench.contracts.geometry import in_moment_field
from dmdbench.contracts.hdf5_inputs import (
    as_int,
    get_checked,
    open_failure,
    read_text,
    read_text_dataset,
)
from dmdbench.contracts.limits import DMD_COLS, DMD_ROWS, MAX_PROGRAM_STEPS, MAX_RUN_SAMPLES
from dmdbench.controller.plausibility import codes_text

FORMAT = "dmdbench.run"
FORMAT_VERSION = 1
_REASON_LEN = 512
_MAX_ATTR_BYTES = 1 << 20  # a non-text root attribute larger than this is not one we wrote
MAX_PID = 1 << 22
"""Largest process id (Linux's pid_max ceiling): a writer_pid beyond is not a process."""
CHUNK_ROWS = 4096
CLOSE_RESERVE = 256 << 10
"""Bytes of disk kept allocated past the data, so that an aborted file can still be closed
with its status on a full disk."""
LIBVER = ("v110", "v110")
"""HDF5 library version bounds of every run file: SWMR needs 1.10's formats, nothing newer
is written, so HDF5 1.10's h5dump and h5py built on any HDF5 >= 1.10 read it."""

# name -> (row shape, dtype); all grow along axis 0.
STREAMS = {
    "schedule": ((3,), np.int64),
    "intensities": ((), np.float64),
    "saturated": ((), bool),
    "centroid": ((2,), np.float64),
    "centroid_filtered": ((2,), np.float64),
    "valid": ((), bool),
    "truth": ((2,), np.float64),
    "truth_valid": ((), bool),
    # pattern strategy moments2 (contracts.patterns.strategies); empty for the others
    "orientation_deg": ((), np.float64),
    "axes_px": ((2,), np.float64),
    "orientation_valid": ((), bool),
    "truth_orientation_deg": ((), np.float64),
    "reason": ((), np.uint8),  # controller.plausibility's code per pass, 0 where valid
    "centroid_time_ns": ((), np.int64),  # mid time of each pass's window (older files: none)
    "intensities_off": ((), np.float64),  # a two-channel detector's off channel (else empty)
}
REQUIRED = ("config", "patterns/scale", "schedule", "intensities", "centroid", "valid")
STATUSES = ("running", "complete", "aborted")
STREAM_ATTRS = {
    "schedule": {"units": "ns", "columns": ["start_ns", "end_ns", "plane_index"],
                 "description": "every pattern slot as it happened on the projector's time axis "
                                "(t = 0 at the start of frame 0); plane_index has no unit"},
    "intensities": {"units": "photoelectrons (detector units; ADC codes after a digitiser); "
                             "lit-mirror-ns on the ideal bench",
                    "description": "the light measured in each slot of /schedule"},
    "saturated": {"units": "", "description": "the ADC clipped in that slot of /schedule"},
    "intensities_off": {"units": "as /intensities, of the off-state detector",
                        "description": "the light the second detector on DMD 2's off-state "
                                       "path measured in each slot of /schedule (strategy "
                                       "dual); empty with one detector, absent in older "
                                       "files"},
    "centroid": {"units": "px (moment grid)", "columns": ["x", "y"],
                 "description": "centroid of each pass of S slots, x = N*I2/I1, y = N*I3/I1; "
                                "(0, 0) where /valid is False"},
    "centroid_filtered": {"units": "px (moment grid)", "columns": ["x", "y"],
                          "description": "/centroid after the median filter"},
    "valid": {"units": "", "description": "the centroid of that pass is valid"},
    "truth": {"units": "px (moment grid)", "columns": ["x", "y"],
              "description": "time-averaged true centroid over the pass's window; (0, 0) where "
                             "/truth_valid is False"},
    "truth_valid": {"units": "", "description": "the window of that pass saw light in the field "
                    "and its truth lies in the moment field"},
    "centroid_time_ns": {"units": "ns", "description": "mid time of each pass's window on the "
                         "projector's time axis: (first slot's start + last slot's end) // 2"},
    "reason": {"units": "", "codes": codes_text(),
               "description": "why the pass's centroid is invalid (0: it is valid); the "
                              "codes in attr codes"},
}
"""The attributes each stream dataset carries (units and meaning, for any HDF5 tool)."""
_MAX_PLANE_BYTES = MAX_PROGRAM_STEPS * DMD_ROWS * DMD_COLS
_SAME_LENGTH = (("schedule", "intensities", "saturated", "intensities_off"),
                ("centroid", "valid", "truth", "truth_valid", "centroid_filtered",
                 "orientation_deg", "axes_px", "orientation_valid", "truth_orientation_deg",
                 "reason", "centroid_time_ns"))


class RunFileError(ValueError):
    """A run file that cannot be read: names the file, the field and the fix."""

    def __init__(self, path, field: str, message: str):
        self.path, self.field = str(path), field
        super().__init__(f"{path}: {field}: {message}")


class RunWriter:
    """Create a run file and append blocks to it.

    ``with RunWriter(...) as w: w.append(...)``: an exception inside the block marks the file
    aborted with the exception as reason (and re-raises); a normal exit marks it complete.

    The path is claimed (contracts.files) from the start to ``close``: no other writer can
    write it meanwhile. The file is written under a temporary name and appears at the path,
    whole, with its first block (or at a complete ``close``): a run that fails before any
    block leaves nothing behind (and, with ``force``, the old file as it was).

    Storage faults (no space, a file-size limit, an I/O error, the file or its folder removed)
    never leave ragged streams: the space each block needs is reserved (posix_fallocate)
    before HDF5 writes a byte of it, with some to spare for closing, so a full disk refuses the
    block cleanly; a write that fails anyway is rolled back to the blocks written before it.
    ``append`` then raises RunFileWriteError (an OSError) naming the cause, and the file keeps
    every block written before it and can still be closed as aborted with that cause."""

    def __init__(self, path, *, config_toml: str, patterns_binary: np.ndarray,
                 patterns_scale: np.ndarray, attrs: dict | None = None, force: bool = False):
        self.path = Path(path)
        self.counts = dict.fromkeys(STREAMS, 0)
        self._closed, self._file, self._fault = True, None, ""
        held = held_claim(self.path)
        self._claim = held or OutputClaim(self.path, force).acquire()
        self._own_claim = held is None
        self._tmp = self._claim.temporary()
        try:
            _probe_space(self._tmp, _header_bytes(config_toml, patterns_binary))
            with h5py.File(self._tmp, "w", libver=LIBVER) as f:  # the empty file just probed
                self._create(f, config_toml, patterns_binary, patterns_scale, attrs or {})
            self._file = h5py.File(self._tmp, "r+", libver=LIBVER)
            self._file.swmr_mode = True
            self._reserve(0)
        except OSError as exc:
            self._discard()
            raise RunFileWriteError(self.path, _storage_cause(exc), kept=False) from exc
        except BaseException:
            self._discard()
            raise
        self._closed = False

    @property
    def committed(self) -> bool:
        """Whether the file is at its path yet (with its first block)."""
        return self._claim.committed

    @staticmethod
    def _create(f, config_toml, patterns_binary, patterns_scale, attrs):
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["status"] = "running"  # variable-length str: str in h5py at every stage
        f.attrs["status_reason"] = ""
        f.attrs["hdf5_libver"] = ",".join(LIBVER)
        f.attrs["writer_pid"] = os.getpid()
        f.attrs["writer_host"] = socket.gethostname()
        f.attrs["created_unix_s"] = time.time()
        for key, value in attrs.items():
            f.attrs[key] = value
        f.create_dataset("config", data=config_toml, dtype=h5py.string_dtype())
        binary = np.asarray(patterns_binary, dtype=np.uint8)
        f.create_dataset("patterns/binary", data=binary, chunks=(1,) + binary.shape[1:],
                         compression="gzip", compression_opts=1)
        f.create_dataset("patterns/scale", data=np.asarray(patterns_scale, dtype=np.float64))
        for name, (row, dtype) in STREAMS.items():
            ds = f.create_dataset(name, shape=(0,) + row, maxshape=(None,) + row, dtype=dtype,
                                  chunks=(CHUNK_ROWS,) + row)
            for key, value in STREAM_ATTRS.get(name, {}).items():
                ds.attrs[key] = value

    def append(self, **blocks: np.ndarray) -> None:
        """Append rows to any of the streams (``schedule=..., intensities=..., centroid=...``),
        then flush, so that the block survives a crash of this process; RunFileWriteError
        (nothing of this block kept) on a storage fault."""
        unknown = set(blocks) - set(STREAMS)
        if unknown:
            raise KeyError(f"unknown run-file streams {sorted(unknown)}; known: {list(STREAMS)}")
        if self._fault:
            raise RunFileWriteError(self.path, self._fault)
        if "truth" in blocks:  # no NaN in the file: a window without truth is (0, 0), flagged
            truth = np.asarray(blocks["truth"], dtype=np.float64).reshape(-1, 2)
            known = np.isfinite(truth).all(axis=1)
            blocks["truth"] = np.where(known[:, None], truth, 0.0)
            # a truth off the moment field (a file's own, of an object leaving it) is kept as
            # it is, flagged: no centroid of the light in the field can be compared with it
            blocks.setdefault("truth_valid", in_moment_field(truth))
        rows = {}
        for name, block in blocks.items():
            row, dtype = STREAMS[name]
            rows[name] = np.asarray(block, dtype=dtype).reshape((-1,) + row)
        try:
            self._check_in_place()
            self._reserve(_bytes_needed(rows))
            self._write(rows)
        except OSError as exc:
            self._fault = _storage_cause(exc)
            self._roll_back()
            raise RunFileWriteError(self.path, self._fault) from exc
        if not self.committed:
            self._claim.commit(self._tmp)

    def _write(self, rows: dict) -> None:
        """Every stream grown by its rows, flushed and synced (the I/O of one block)."""
        for name, block in rows.items():
            ds = self._file[name]
            n = self.counts[name]
            ds.resize(n + block.shape[0], axis=0)
            ds[n:] = block
        self._file.flush()
        os.fsync(self._file.id.get_vfd_handle())
        for name, block in rows.items():
            self.counts[name] += block.shape[0]

    def _reserve(self, need: int) -> None:
        """Disk space for ``need`` more bytes of HDF5 data and metadata, and CLOSE_RESERVE
        to close the file, allocated now (posix_fallocate): a full disk or a file-size limit
        is found here, before HDF5 writes anything. A file system that cannot preallocate
        is written without it."""
        start = self._file.id.get_filesize()  # HDF5's end of data: allocated below it
        try:
            reserve_space(self._file.id.get_vfd_handle(), start, start + need + CLOSE_RESERVE)
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                raise

    def _check_in_place(self) -> None:
        """FileNotFoundError when the file is no longer at its path (removed, or its folder):
        blocks written now would be lost with the last handle on it."""
        if not self.committed:
            return
        st = os.fstat(self._file.id.get_vfd_handle())
        try:
            now = os.stat(self.path)
        except OSError:
            now = None
        if now is None or (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino):
            raise _Removed(errno.ENOENT, "the run file was removed from its folder (or the "
                                         "folder itself) during the run")

    def _roll_back(self) -> None:
        """Every stream back to the rows of the blocks written whole (best effort: the file is
        already failing)."""
        try:
            for name, n in self.counts.items():
                if self._file[name].shape[0] != n:
                    self._file[name].resize(n, axis=0)
            self._file.flush()
        except (OSError, RuntimeError, ValueError):
            pass

    def close(self, status: str = "complete", reason: str = "") -> None:
        if self._closed:
            return
        self._closed = True
        if status != "complete":
            self._trim_to_common_length()
        try:
            self._file.close()
        except (OSError, RuntimeError):
            pass  # a failing disk: what was flushed is what the file keeps
        if not self.committed and (status != "complete" or self._fault):
            self._discard()  # no block was ever written: nothing to keep
            return
        target = self.path if self.committed else self._tmp
        try:
            with h5py.File(target, "r+", libver=LIBVER) as f:
                f.attrs["status"] = status
                f.attrs["status_reason"] = reason[: _REASON_LEN - 1]
                f.attrs["closed_unix_s"] = time.time()
            if not self.committed:
                self._claim.commit(self._tmp)
        except BaseException:
            if not self.committed:
                self._discard()
            raise
        finally:
            self._release()

    def _trim_to_common_length(self) -> None:
        """An aborted file's streams cut to the passes they all reached (the median filter lags
        the centroids when its tail could not be written), the slots to those passes' slots."""
        slots, passes = _SAME_LENGTH
        n, m = self.counts[slots[0]], self.counts[passes[0]]
        per_pass = n // m if m and n % m == 0 else None  # whole blocks: n = S·m
        common = min((self.counts[name] for name in passes if self.counts[name]), default=0)
        targets = dict.fromkeys(passes, common)
        targets.update(dict.fromkeys(slots, per_pass * common if per_pass else min(
            (self.counts[name] for name in slots if self.counts[name]), default=0)))
        try:
            for name, target in targets.items():
                if self.counts[name] > target:
                    self._file[name].resize(target, axis=0)
                    self.counts[name] = target
            self._file.flush()
        except (OSError, RuntimeError, ValueError):
            pass

    def _discard(self) -> None:
        """Remove the temporary and give the claim back (a failed start leaves nothing)."""
        if self._file is not None:
            try:
                self._file.close()
            except (OSError, RuntimeError):
                pass
        self._tmp.unlink(missing_ok=True)
        self._release()

    def _release(self) -> None:
        if self._own_claim:
            self._claim.release()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, _traceback):
        if exc_type is None:
            self.close("complete")
        else:
            name = "interrupted (Ctrl-C)" if exc_type is KeyboardInterrupt else exc_type.__name__
            self.close("aborted", f"{name}: {exc}" if str(exc) else name)
        return False


class RunFileWriteError(OSError):
    """A block the run file could not take (a storage fault): names the file and the cause;
    the blocks before it are kept."""

    def __init__(self, path, cause: str, kept: bool = True):
        self.path, self.cause = str(path), cause
        super().__init__(f"run file {path}: {cause}" + ("" if kept else
                                                          "; nothing was written"))


class _Removed(FileNotFoundError):
    """The run file is no longer at its path."""


def _storage_cause(exc: OSError) -> str:
    """One line naming a storage fault: what the system said, and its errno name (HDF5's
    own messages span lines and name the temporary: its errno says it better)."""
    name = errno.errorcode.get(exc.errno or 0, "")
    if isinstance(exc, _Removed):
        return f"{exc.strerror} ({name})"
    if name:
        return f"{os.strerror(exc.errno)} ({name})"
    return (str(exc).splitlines() or ["I/O error"])[0]


def _header_bytes(config_toml: str, patterns_binary) -> int:
    """An upper bound on a new run file before its first block: the planes uncompressed,
    the config, the empty streams' headers."""
    planes = np.asarray(patterns_binary).size
    return planes + 2 * len(config_toml.encode()) + (256 << 10) + CLOSE_RESERVE


def _probe_space(path: Path, size: int) -> None:
    """Create ``path`` (it must not exist) and check that ``size`` bytes can be allocated for
    it (posix_fallocate), then give them back: a full disk or a file-size limit is found
    before HDF5 writes a byte (HDF5 that fails to write its header can crash the process)."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
    try:
        try:
            reserve_space(fd, 0, size)
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                raise
        os.ftruncate(fd, 0)
    finally:
        os.close(fd)


def reserve_space(fd: int, start: int, end: int) -> None:
    """Disk blocks for bytes [start, end) of the open file ``fd`` (its size grows to at least
    ``end``); the I/O boundary the storage-fault tests inject their faults at."""
    os.posix_fallocate(fd, start, end - start)


def _bytes_needed(rows: dict) -> int:
    """An upper bound on what a block adds to the file: its rows, a fresh chunk of every
    stream it grows, and room for the B-tree and heap updates."""
    data = sum(block.nbytes for block in rows.values())
    chunks = sum(CHUNK_ROWS * block.itemsize * int(np.prod(block.shape[1:]))
                 for block in rows.values())
    return 2 * (data + chunks) + (64 << 10)


@dataclass
class Run:
    """A run file read back: attrs and every stream as numpy arrays."""

    path: str
    attrs: dict
    config: str
    patterns_binary: np.ndarray
    patterns_scale: np.ndarray
    streams: dict

    @property
    def status(self) -> str:
        return self.attrs["status"]

    def __getattr__(self, name):
        streams = self.__dict__.get("streams", {})
        if name in streams:
            return streams[name]
        raise AttributeError(name)


def read_run(path, *, load_patterns: bool = True) -> Run:
    """Read a run file; a file left ``running`` by a dead writer is reported as aborted."""
    path = Path(path)
    if not path.exists():
        raise RunFileError(path, "file", "does not exist")
    if not h5py.is_hdf5(path):
        raise RunFileError(path, "file", "is not an HDF5 file (truncated or another format)")
    try:
        with _open(path) as f:
            return _read(path, f, load_patterns)
    except (OSError, KeyError, RuntimeError, TypeError) as exc:  # h5py's ways of saying damaged
        in_use = open_failure(path, exc) if isinstance(exc, OSError) else None
        if in_use:  # held open by another writer: not a damaged file
            raise RunFileError(path, "file", in_use) from None
        raise RunFileError(path, "file", f"cannot be read (truncated or damaged?): {exc}") from exc


def _open(path: Path) -> h5py.File:
    """Open for reading: a plain open first, which checks the file's length against its header;
    only a file still marked open for writing (a live writer, or one that died) is then opened
    as an SWMR reader. (An SWMR reader skips that check, and on a truncated file it retries
    the missing metadata for ever.)"""
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        text = str(exc)
        if "truncated file" in text:
            sizes = re.search(r"eof = (\d+).*stored_eof = (\d+)", text)
            held = f": {sizes[1]} of its {sizes[2]} bytes" if sizes else ""
            raise RunFileError(path, "file", f"is truncated{held}; it was cut after it was "
                               "written (a crash leaves it whole): copy it again") from None
        if "already open for write" not in text:
            raise
    return h5py.File(path, "r", swmr=True)


def _read(path, f, load_patterns) -> Run:
    attrs = _read_attrs(path, f)
    _check_attrs(path, attrs)
    for name in (*REQUIRED, *STREAMS, "patterns/binary"):  # links and sources that hide data
        found = get_checked(f, name, lambda field, msg: RunFileError(path, field, msg))
        if found is None and name in REQUIRED:
            raise RunFileError(path, f"/{name}", "required dataset is missing")
    _check_streams(path, f, attrs["status"])
    if attrs["status"] == "running":
        _check_writer(path, attrs)
    streams = {name: f[name][()] for name in STREAMS if name in f}
    binary = f["patterns/binary"][()] if load_patterns and "patterns/binary" in f else None
    config = read_text_dataset(f["config"], "/config", _error_of(path))
    return Run(str(path), attrs, config, binary, f["patterns/scale"][()], streams)


def _error_of(path):
    return lambda field, message: RunFileError(path, field, message)


def _read_attrs(path, f) -> dict:
    """The root attributes, each bounded before it is read: text through read_text (strict
    UTF-8, its size checked first), anything else at most _MAX_ATTR_BYTES."""
    attrs = {}
    for name in f.attrs:
        attr = f.attrs.get_id(name)
        if isinstance(attr.get_type(), h5py.h5t.TypeStringID):
            attrs[name] = read_text(f, name, _error_of(path), field=f"attrs.{name}")
            continue
        if attr.get_storage_size() > _MAX_ATTR_BYTES:
            raise RunFileError(path, f"attrs.{name}", f"declares {attr.get_storage_size():,} "
                               f"bytes, more than a run file's attribute holds "
                               f"({_MAX_ATTR_BYTES:,}); remove it")
        attrs[name] = _text(f.attrs[name])
    return attrs


def _check_writer(path, attrs) -> None:
    """A file still ``running`` whose writer is gone (or cannot be named) is reported
    aborted; its writer_pid is range-checked before it is signalled (never a pid <= 0). A
    writer on another host cannot be checked: its status is trusted."""
    if attrs.get("writer_host") != socket.gethostname():
        return
    try:
        pid = as_int(attrs.get("writer_pid"), "attrs.writer_pid", _error_of(path), 1, MAX_PID)
    except RunFileError as exc:
        pid, why = None, str(exc).rpartition(": ")[2]
    else:
        why = "is missing" if pid is None else ""
    if pid is not None and _writer_alive(pid):
        return
    attrs["status"] = "aborted"
    attrs["status_reason"] = (
        f"writer process {pid} ended without closing the file (killed?); every flushed block "
        "is kept" if pid is not None else
        f"the file says running but its writer_pid {why}, so its writer cannot be checked: "
        "read as aborted; every flushed block is kept")


def _check_attrs(path, attrs) -> None:
    """format, format_version and status must be there and make sense."""
    if attrs.get("format") != FORMAT:
        raise RunFileError(path, "attrs.format", f"is {attrs.get('format')!r}, expected {FORMAT!r}")
    version = attrs.get("format_version")
    # a RunFileError naming the file's attribute, not check_int's TypeError or ValueError
    if isinstance(version, bool) or not isinstance(version, int | np.integer) or version < 1:
        raise RunFileError(path, "attrs.format_version",
                           f"is {version!r}; expected an integer >= 1 (this dmdbench writes "
                           f"{FORMAT_VERSION})")
    if version > FORMAT_VERSION:
        raise RunFileError(path, "attrs.format_version",
                           f"is {version}; this dmdbench reads up to {FORMAT_VERSION}: upgrade it")
    if attrs.get("status") not in STATUSES:
        raise RunFileError(path, "attrs.status",
                           f"is {attrs.get('status')!r}; expected one of {', '.join(STATUSES)}")


def _check_streams(path, f, status: str) -> None:
    """Every stream present has its row shape and dtype kind; in a complete file the streams
    of one kind (slots, centroids) that were written have equal lengths (a crashed writer may
    leave them ragged)."""
    kinds = {np.dtype(np.int64): "iu", np.dtype(np.float64): "f", np.dtype(bool): "b",
             np.dtype(np.uint8): "u"}
    for name, (row, dtype) in STREAMS.items():
        ds = f.get(name)
        if ds is None:
            continue
        if not isinstance(ds, h5py.Dataset) or ds.shape[1:] != row or ds.ndim != 1 + len(row):
            got = ds.shape if isinstance(ds, h5py.Dataset) else "a group"
            raise RunFileError(path, f"/{name}", f"must be (n, {', '.join(map(str, row))}) "
                               f"rows, got {got}".replace("(n, )", "(n,)"))
        if ds.dtype.kind not in kinds[np.dtype(dtype)]:
            raise RunFileError(path, f"/{name}", f"must be {np.dtype(dtype)}, got {ds.dtype}")
        if len(ds) > MAX_RUN_SAMPLES:  # checked before a row is read
            raise RunFileError(path, f"/{name}", f"declares {len(ds):,} rows, more than a run "
                               f"can hold (the limit of {MAX_RUN_SAMPLES:,} samples)")
    config = f["config"]
    if not isinstance(config, h5py.Dataset) or config.shape != () or config.dtype.kind not in "OSU":
        raise RunFileError(path, "/config", "must be one string (the run's TOML text)")
    scale, binary = f["patterns/scale"], f.get("patterns/binary")
    if (not isinstance(scale, h5py.Dataset) or scale.ndim != 1 or scale.dtype.kind not in "iuf"
            or len(scale) < 1):
        raise RunFileError(path, "/patterns/scale", "must be a 1-D numeric dataset (P,), P >= 1")
    if isinstance(binary, h5py.Dataset) and (binary.ndim != 3 or len(binary) < 1):
        raise RunFileError(path, "/patterns/binary", f"must be (Q >= 1, rows, cols): the "
                           f"planes DMD 2 shows, got {binary.shape}")
    if isinstance(binary, h5py.Dataset) and binary.size > _MAX_PLANE_BYTES:
        raise RunFileError(path, "/patterns/binary", f"declares {binary.shape}, more than "
                           f"{MAX_PROGRAM_STEPS} planes of {DMD_ROWS} x {DMD_COLS} can hold")
    if status != "complete":
        return
    for group in _SAME_LENGTH:
        lengths = {n: len(f[n]) for n in group if n in f and len(f[n])}  # empty: not written
        if len(set(lengths.values())) > 1:
            raise RunFileError(path, f"/{group[0]}", f"lengths differ in a complete file: "
                               f"{lengths}; the file was altered after it was written")


def _writer_alive(pid: int) -> bool:
    """Whether process ``pid`` (>= 1) of this host is alive."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _text(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value
