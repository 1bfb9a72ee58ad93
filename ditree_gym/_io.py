"""Atomic file writes: a result file is either complete or absent, never half-written."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import re
import shlex
import socket
import sys
import tempfile
import threading
import time
import warnings
import zipfile
from pathlib import Path

import numpy as np


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: The mark in the name of every temporary this package writes, ``.<stem>.ditree-tmp-<random><suffix>``:
#: :func:`remove_temp_files` removes names of exactly that form and nothing else (a user's ``.notes.md``
#: or ``.zenodo.json`` in a result folder is theirs).
TEMP_MARK = ".ditree-tmp-"
_TEMP_NAME = re.compile(r"\..*" + re.escape(TEMP_MARK) + r"[a-z0-9_]+(\.[^.]*)?")


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed.

    The temporary name keeps ``path``'s suffix, so writers that pick a format from it still work.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_beside(path)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; results are ordinary files
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def json_safe(value):
    """``value`` with every NaN / inf float replaced by None (strict JSON has neither) and numpy
    scalars and arrays, dataclasses, tuples and paths made plain, recursively."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and callable(value.item) and getattr(value, "ndim", None) == 0:
        value = value.item()  # numpy scalar
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (a reader never sees half a table)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path, payload) -> Path:
    """Write ``payload`` as indented, strict JSON (NaN and inf become null), atomically."""
    return write_text(path, json.dumps(json_safe(payload), indent=2, allow_nan=False) + "\n")


class _NonStandardJSON(ValueError):
    pass


def _no_constant(name: str):
    raise _NonStandardJSON(name)


def read_json_object(path, what: str = "file") -> dict:
    """The JSON object in ``path``; a ValueError naming the file when it is missing, not strict JSON (``NaN``,
    ``Infinity`` tokens included: :func:`write_json` never writes them) or not an object."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ValueError(f"{path}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot read this {what} ({type(err).__name__}: {err})") from None
    try:
        value = json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: damaged {what}, not valid JSON ({err})") from None
    except _NonStandardJSON as err:
        raise ValueError(f"{path}: damaged {what}, it holds the non-standard JSON token {err.args[0]} (files this "
                         f"project writes never do: a missing number is null)") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: damaged {what}, expected a JSON object, found {type(value).__name__}")
    return value


def exact_float32(values):
    """``values`` as float32 when that loses nothing (the sampler's and the expert's torques are float32
    numbers carried in float64), else unchanged: halves a stored trajectory without changing a bit."""
    a = np.asarray(values)
    f = a.astype(np.float32)
    return f if np.array_equal(f.astype(a.dtype), a) else a


def sha256_file(path) -> str:
    """Hex SHA-256 of a file's bytes (what a sidecar records to prove its arrays are its own)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


#: The key under which a sidecar records the SHA-256 of its own content (:func:`content_sha256`).
SIDECAR_SHA256 = "sidecar_sha256"


def content_sha256(payload: dict) -> str:
    """Hex SHA-256 of a sidecar's content: its canonical JSON (sorted keys, no spaces, strict), the
    :data:`SIDECAR_SHA256` entry left out. Equal for the dict written and the dict read back (floats
    round-trip exactly), whatever the file's layout; any edited value changes it."""
    body = {k: v for k, v in json_safe(payload).items() if k != SIDECAR_SHA256}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def content_check(payload: dict) -> bool | None:
    """Whether a sidecar read back is the one written: True (its recorded content checksum matches),
    False (it was edited after it was saved, or its checksum entry is not a checksum: a ``null``
    there switches nothing off), None (it has no such entry: written before sidecars did)."""
    if SIDECAR_SHA256 not in payload:
        return None
    recorded = payload[SIDECAR_SHA256]
    return isinstance(recorded, str) and recorded == content_sha256(payload)


class SaveError(ValueError):
    """A result that could not be written (disk full, folder read-only, ...); nothing of it was left behind."""


def _temp_beside(path: Path) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}{TEMP_MARK}", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    return Path(tmp)


#: The zip timestamp of every npz member: fixed, so that equal arrays encode to equal bytes
#: (numpy's savez stamps the current time, so two saves of one array differ in their bytes and checksum).
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def npz_bytes(arrays: dict) -> bytes:
    """``arrays`` as the bytes of a compressed ``.npz`` that :func:`numpy.load` reads, deterministically.

    The members are written as :func:`numpy.savez_compressed` writes them (``<name>.npy``, deflate,
    zip64), in the dict's order, but with a fixed timestamp and creator: the bytes depend on the
    arrays alone (and on zlib's version, which fixes its deflate output), so every writer (a worker
    process, a Ray node, the driver) gives the same file. No pickled objects.
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, value in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3  # unix, on every platform (ZipInfo says 0 on Windows)
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)
    return buf.getvalue()


def write_pair(npz, data: bytes | None, sidecar, meta: dict) -> tuple[Path | None, Path]:
    """Write the npz bytes ``data`` to ``npz`` and the JSON object ``meta`` to ``sidecar``, as a pair.

    The pair primitive under the store's one writer (:func:`ditree_gym.store.write`, which encodes
    the arrays with :func:`npz_bytes` and fills in the sidecar's arrays record). ``data`` None: a
    JSON-only product (an older npz beside it is removed). Both files are written in full to
    temporaries first; only then the old sidecar (if any) is removed, the npz renamed into place and
    the sidecar last. A failure while writing (a full disk, a read-only folder) leaves the previous
    pair as it was and no temporary: a :class:`SaveError` naming the file. A sidecar on disk thus
    always has its own arrays beside it; a lone npz is an interrupted save, which readers name. The
    sidecar records its content checksum (:data:`SIDECAR_SHA256`). Returns ``(npz or None, sidecar)``.
    """
    npz, sidecar = Path(npz), Path(sidecar)
    temps: list[Path] = []
    try:
        sidecar.parent.mkdir(parents=True, exist_ok=True)
        tmp_npz = None
        if data is not None:
            tmp_npz = _temp_beside(npz)
            temps.append(tmp_npz)
            tmp_npz.write_bytes(data)
        tmp_json = _temp_beside(sidecar)
        temps.append(tmp_json)
        meta = json_safe(meta)
        meta.pop(SIDECAR_SHA256, None)
        meta[SIDECAR_SHA256] = content_sha256(meta)
        tmp_json.write_text(json.dumps(meta, indent=2, allow_nan=False) + "\n")
        for t in temps:
            os.chmod(t, 0o666 & ~_umask())
        sidecar.unlink(missing_ok=True)  # from here on, the old pair is no longer a result
        if tmp_npz is not None:
            os.replace(tmp_npz, npz)
        os.replace(tmp_json, sidecar)
        if data is None:
            npz.unlink(missing_ok=True)  # an older pair's arrays are not this JSON-only product's
    except OSError as err:
        raise SaveError(f"cannot save the result {sidecar.with_suffix('')} ({err.strerror or err}"
                        f"{'' if not err.filename else ': ' + str(err.filename)}); it is not saved and no partial file is left") from None
    finally:
        for t in temps:
            t.unlink(missing_ok=True)
    return (None if data is None else npz), sidecar


def is_temp_file(path) -> bool:
    """Whether ``path`` is hidden (its name starts with a dot), which a result never is: readers skip
    it. It is a temporary of a killed write (:func:`is_write_temp`), the lock of a folder
    (:data:`LOCK_FILE`) or a user's own file; only the first kind is ever removed."""
    return Path(path).name.startswith(".")


def is_write_temp(path) -> bool:
    """Whether ``path`` is a temporary of this package's atomic writes (``.<stem>.ditree-tmp-<random><suffix>``,
    :data:`TEMP_MARK`), which a killed write leaves behind; no other name is."""
    return _TEMP_NAME.fullmatch(Path(path).name) is not None


def remove_temp_files(folder) -> list[Path]:
    """Delete the temporaries a killed writer left in ``folder`` (:func:`is_write_temp`: a user's own
    dot-files stay); returns them. Only the folder's one writer may call it (:class:`FolderLock`):
    another writer's temporaries are the files it is writing."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    stale = [p for p in folder.iterdir() if is_write_temp(p) and p.is_file()]
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


#: The lock file of a folder that a driver writes (:class:`FolderLock`); it records its holder.
LOCK_FILE = ".ditree-gym.lock"


class FolderBusy(ValueError):
    """A folder that another process is writing (:class:`FolderLock`): two writers of one folder remove
    each other's temporaries and overwrite each other's results."""


#: The folders this process holds: resolved path -> [lock file descriptor, depth, pid].
_HELD: dict[str, list] = {}
_HELD_GUARD = threading.Lock()


class FolderLock:
    """The one-writer lock of ``folder``, taken now: a :class:`FolderBusy` naming the holder (pid, host,
    command, since when) when another process holds it. Held until :meth:`release` (or the end of a
    ``with`` block).

    An exclusive ``flock`` on :data:`LOCK_FILE` in the folder (created if needed): the system releases
    it when its process ends in any way, so a killed driver never leaves a stale lock. Re-entrant in
    one process (a driver that writes a folder through several layers, or nested runs, holds it once),
    released when its last holder releases it; the lock file is then removed. On a file system
    without locks (some network mounts) a warning says so and nothing is locked.
    """

    def __init__(self, folder, what: str = "output folder"):
        self.folder = Path(folder).resolve()
        self._key = str(self.folder)
        self._held = False
        with _HELD_GUARD:
            held = _HELD.get(self._key)
            if held is not None and held[2] == os.getpid():  # a forked child's copy is not its lock
                held[1] += 1
            else:
                _HELD[self._key] = [self._take(what), 1, os.getpid()]
        self._held = True

    def _take(self, what: str) -> int | None:
        import fcntl

        path = self.folder / LOCK_FILE
        for _ in range(10):
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as err:
                raise ValueError(f"cannot lock the {what} {str(self.folder)!r}: cannot open its lock file {LOCK_FILE} "
                                 f"({err.strerror or err})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _lock_holder(fd)
                os.close(fd)
                raise FolderBusy(f"the {what} {str(self.folder)!r} is being written by another process ({holder}); "
                                 f"two writers of one folder remove each other's temporaries and overwrite each "
                                 f"other's results: wait for it to finish (or stop it), or use another "
                                 f"{what}") from None
            except OSError as err:
                os.close(fd)
                warnings.warn(f"cannot lock the {what} {self.folder} ({err.strerror or err}): nothing stops a second "
                              f"writer there", RuntimeWarning, stacklevel=3)
                return None
            # Its last holder removes the file when it lets go: a lock taken on a file no longer at that
            # path excludes nobody, so take the one there now.
            try:
                here = os.stat(path)
            except FileNotFoundError:
                here = None
            mine = os.fstat(fd)
            if here is not None and (here.st_dev, here.st_ino) == (mine.st_dev, mine.st_ino):
                os.ftruncate(fd, 0)
                os.write(fd, (json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                          "command": shlex.join(sys.argv), "since": time.strftime("%Y-%m-%dT%H:%M:%S")})
                              + "\n").encode())
                return fd
            os.close(fd)
        raise FolderBusy(f"cannot lock the {what} {str(self.folder)!r}: its lock file {LOCK_FILE} keeps being "
                         f"replaced (another writer is starting and stopping there)")

    def release(self) -> None:
        """Let go of the lock (once; again does nothing). The last holder in this process removes the lock file."""
        if not self._held:
            return
        self._held = False
        with _HELD_GUARD:
            held = _HELD.get(self._key)
            if held is None:
                return
            held[1] -= 1
            if held[1] > 0:
                return
            del _HELD[self._key]
            fd = held[0]
            if fd is None:
                return
            try:  # removed while still held, so that a process waiting on this file finds it gone (see _take)
                here, mine = os.stat(self.folder / LOCK_FILE), os.fstat(fd)
                if (here.st_dev, here.st_ino) == (mine.st_dev, mine.st_ino):
                    os.unlink(self.folder / LOCK_FILE)
            except OSError:
                pass
            os.close(fd)

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _lock_holder(fd: int) -> str:
    """Who holds the lock of the file ``fd``, as its holder recorded it."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        info = json.loads(os.read(fd, 1 << 16).decode() or "{}")
    except (OSError, ValueError):
        info = {}
    if not isinstance(info, dict) or "pid" not in info:
        return "it has not recorded which yet"
    return (f"pid {info.get('pid')} on host {info.get('host')}, since {info.get('since')}: "
            f"{info.get('command') or 'a Python process'}")


def check_out_folder(out, what: str = "output folder") -> Path:
    """``out`` as a folder that exists (created if needed) and can be written, or a ValueError naming it.

    Called before any planning, so a bad ``--out`` never costs a planned candidate.
    """
    if out is None or (isinstance(out, str) and not out.strip()):
        raise ValueError(f"the {what} must be a folder path, got {out!r}")
    if not isinstance(out, (str, os.PathLike)):
        raise TypeError(f"the {what} must be a path, got {type(out).__name__}")
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"the {what} {str(folder)!r} exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=f".write-probe{TEMP_MARK}", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ValueError(f"the {what} {str(folder)!r} cannot be written ({err.strerror or err})") from None
    return folder


def write_csv(path, rows: list[dict], columns: list[str] | None = None) -> Path:
    """Write ``rows`` as CSV with ``columns`` (default: every key with a scalar value, in first-seen
    order; other keys are left out), None as an empty cell, atomically."""
    columns = columns or list(dict.fromkeys(k for r in rows for k in r if not isinstance(r[k], (dict, list))))
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in columns})
    return Path(path)
