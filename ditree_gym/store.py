"""One store for saved runs: how every product is written, read back, verified and reused.

A saved product is a pair under one :class:`Stem` (a path without suffix): ``<stem>.json``, its
sidecar (strict JSON), and ``<stem>.npz``, its arrays (none for a JSON-only product, such as a
benchmark row). Plans (:class:`~ditree_gym.planners.results.PlanResult`), fused and shortcut results
(:class:`~ditree_gym.hybrid.HybridResult`), pool trajectories
(:class:`~ditree_gym.hybrid.pool.PoolTrajectory`) and the runner's products are all written by
:func:`write` and read by :func:`read`; whether a saved product stands for the one a caller would
make is :func:`reuse`, the one reuse rule. The owners add only what their content means (a plan's
summary against its arrays, a fused result's replay) in a ``from_saved`` built on the pair that
:func:`read` returns, so a reused product's files are read and hashed once.

**The sidecar schema.** Its ``"arrays"`` record is the writer's: ``{"file": "<stem name>.npz",
"sha256": <hex SHA-256 of the npz's bytes>, "shapes": {name: [dims]}}``, plus the owner's own keys
(``compact``, ``trajectory_omitted``); a JSON-only product has none. The writer adds the sidecar's
content checksum (:data:`~ditree_gym._io.SIDECAR_SHA256`). Two older layouts read alike (committed
files are never rewritten): a pool trajectory's ``{"file", "sha256"}`` (no shapes), and a fused
result's ``"arrays": "<name>.npz"`` with ``"arrays_sha256"`` and ``"compact"`` beside it.

**The load rule** (:func:`read`, "no number without its arrays"): the sidecar is read once, as a
strict JSON object; the npz's bytes are read once, hashed, compared with the recorded SHA-256, and
the arrays are loaded from those same bytes (no pickles), their shapes compared with the recorded
ones. The content checksum is checked: a sidecar edited after it was saved, or whose checksum entry
is damaged (``null`` included), never counts as intact; one that records none (written before
sidecars did) is refused as unsealed, except by the one migration that seals such files after
replaying their numbers (``ditree-gym seal``, :func:`seal`; it reads them with ``unsealed=True``).
A checksum guards against accidental edits and mixed files, not against a forged number (anyone can
recompute one): the numbers a table shows come from replayed arrays, which the owners rebuild.

This module is the ground floor beside :mod:`ditree_gym._io`: it imports nothing else of the package.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import warnings
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ditree_gym._io import (SIDECAR_SHA256, content_check, content_sha256, json_safe, npz_bytes, read_json_object,
                            write_pair, write_text)

#: The suffixes of a product's two files, which :meth:`Stem.of` drops.
SUFFIXES = (".npz", ".json")


class StoreError(ValueError):
    """A saved product that is missing, damaged, or whose arrays are not its own (the message names the file)."""


class Unsealed(StoreError):
    """A product whose sidecar records no content checksum (written before sidecars did, or with its
    checksum removed): not damaged, but unvouched for. :func:`reuse` raises it rather than making
    the product again over it (it may be someone's older result): ``ditree-gym seal`` replays and seals it."""


class ProductClash(ValueError):
    """A stem holding another product than the one asked for (another identity); ``differ`` says how
    (:func:`mismatch`: ``{dotted key: (saved, wanted)}``)."""

    def __init__(self, message: str, differ: dict | None = None):
        super().__init__(message)
        self.differ = dict(differ or {})


@dataclass(frozen=True)
class Stem:
    """Where a product is saved: a path without suffix (``runs/x/seed42-dgb0.85-rs1``), whose files are
    ``<stem>.npz`` and ``<stem>.json``. A dot inside the name is part of it (``dgb0.85`` is no suffix).
    A path-like, so it may be passed wherever a path is."""

    path: Path

    def __post_init__(self):
        object.__setattr__(self, "path", Path(self.path))

    @classmethod
    def of(cls, path) -> "Stem":
        """The stem of ``path``: a stem, a path without suffix, or either file of a product (its
        ``.npz`` / ``.json`` suffix dropped)."""
        if isinstance(path, Stem):
            return path
        p = Path(path)
        return cls(p.with_suffix("") if p.suffix in SUFFIXES else p)

    def file(self, suffix: str) -> Path:
        """The stem's file with ``suffix`` (``".png"``): appended, never replacing a dotted part of the name."""
        return self.path.with_name(self.path.name + suffix)

    @property
    def npz(self) -> Path:
        return self.file(".npz")

    @property
    def json(self) -> Path:
        return self.file(".json")

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def parent(self) -> Path:
        return self.path.parent

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    def __str__(self) -> str:
        return str(self.path)


# ----- identities --------------------------------------------------------------------------------

def plain(value):
    """``value`` as JSON stores it (:func:`~ditree_gym._io.json_safe`, then through strict JSON: tuples
    are lists, keys strings, NaN null): the one normalisation under which identities are compared."""
    return json.loads(json.dumps(json_safe(value), allow_nan=False))


def mismatch(identity: dict, sidecar, *, exact: int = 0) -> dict:
    """``{dotted key: (saved, wanted)}`` wherever ``sidecar`` does not hold what ``identity`` names.

    A nested subset match, on values as JSON stores them (:func:`plain`): a dict in ``identity`` is
    matched key by key, a ``None`` also matches a key the sidecar lacks, any other value must be
    equal. ``exact``: the depth from which a value is compared whole, a dict included (0 or False:
    never; 1 or True: under the identity's own keys, so that a row made from the checksums of more
    inputs than asked is another row; 2: under the keys of its dicts, so that a run whose identity
    keys sit under ``params`` matches only with each of them equal)."""
    saved = sidecar if isinstance(sidecar, dict) else {}
    wanted = plain(identity)
    return _differ(wanted, plain({k: saved[k] for k in wanted if k in saved}), "", int(exact))


def _differ(wanted: dict, saved: dict, prefix: str, whole_at: int) -> dict:
    differ = {}
    for k, v in wanted.items():
        have = saved.get(k)
        if isinstance(v, dict) and isinstance(have, dict) and whole_at != 1:
            differ.update(_differ(v, have, f"{prefix}{k}.", max(whole_at - 1, 0)))
        elif v != have:
            differ[f"{prefix}{k}"] = (have, v)
    return differ


def describe(differ: dict) -> str:
    """``differ`` (:func:`mismatch`) as one line, each value cut to 60 characters."""
    def short(v):
        text = repr(v)
        return text if len(text) <= 60 else text[:57] + "..."

    return "; ".join(f"{k}: saved {short(a)}, now {short(b)}" for k, (a, b) in differ.items())


# ----- writing -------------------------------------------------------------------------------------

class Encoded(NamedTuple):
    """A product ready to write: the npz's bytes (None: JSON only) and its sidecar, JSON-safe, with
    the arrays record filled in (the content checksum is added on writing)."""

    data: bytes | None
    sidecar: dict


def encode(arrays: dict | None, sidecar: dict, name: str) -> Encoded:
    """``arrays`` (name -> array; None: a JSON-only product) and ``sidecar`` of the product saved under
    the stem named ``name``, encoded: the npz's bytes (:func:`~ditree_gym._io.npz_bytes`, the same
    bytes for the same arrays in any process) and the sidecar with its ``"arrays"`` record (the
    owner's keys there kept, ``file``, ``sha256`` and ``shapes`` set). A worker encodes, the driver
    writes (:func:`write_encoded`)."""
    sidecar = json_safe(dict(sidecar))
    sidecar.pop(SIDECAR_SHA256, None)
    if arrays is None:
        return Encoded(None, sidecar)
    data = npz_bytes(arrays)
    own = sidecar.get("arrays", {})
    if not isinstance(own, dict):
        raise TypeError(f"a product's sidecar 'arrays' entry is the writer's record of its npz, got {own!r}")
    sidecar["arrays"] = {**own, "file": name + ".npz", "sha256": hashlib.sha256(data).hexdigest(),
                         "shapes": {k: list(np.shape(v)) for k, v in arrays.items()}}
    return Encoded(data, sidecar)


def write_encoded(stem, enc: Encoded) -> tuple[Path | None, Path]:
    """Write an encoded product to ``stem.npz`` (unless JSON-only) and ``stem.json`` as a pair
    (:func:`~ditree_gym._io.write_pair`: a failure leaves the previous pair as it was and raises
    :class:`~ditree_gym._io.SaveError`). Returns ``(npz or None, json)``."""
    stem = Stem.of(stem)
    return write_pair(stem.npz, enc.data, stem.json, enc.sidecar)


def write(stem, arrays: dict | None, sidecar: dict) -> tuple[Path | None, Path]:
    """Save a product (:func:`encode`, then :func:`write_encoded`): the one writer of every plan, fused
    result, pool trajectory and runner product. Returns ``(npz or None, json)``."""
    stem = Stem.of(stem)
    return write_encoded(stem, encode(arrays, sidecar, stem.name))


# ----- reading ------------------------------------------------------------------------------------

def read_json(path, what: str, error: type[ValueError] = StoreError) -> dict:
    """The strict JSON object in ``path``, else ``error`` naming the file (missing, not UTF-8, truncated,
    a ``NaN`` token, not an object)."""
    try:
        return read_json_object(path, what)
    except ValueError as err:
        raise error(str(err)) from None


@dataclass(frozen=True)
class Saved:
    """A saved product read back by :func:`read`, its arrays verified against its sidecar.

    ``stem``; ``sidecar``: the JSON object as read (None: a bare npz, read with ``bare=True``);
    ``record``: its arrays record in the current layout (``file``, ``sha256``, ``shapes`` where the
    file recorded them, and the owner's keys; None: JSON-only or bare); ``arrays``: name -> array as
    stored, dtype and shape included (None: JSON-only); ``sha256``: hex SHA-256 of the npz's bytes
    that were read (what a derived product records as its input; None: JSON-only); ``content``: the
    sidecar's content checksum, True (it holds), None (none recorded: a bare npz, or an unsealed file
    read by the migration with ``unsealed=True``) or False (edited or damaged; :func:`reuse` never
    returns such a product, :meth:`check_content` raises for it).
    """

    stem: Stem
    sidecar: dict | None
    record: dict | None
    arrays: dict | None
    sha256: str | None
    content: bool | None

    def check_content(self, error: type[ValueError] = StoreError) -> bool:
        """True when the sidecar's content checksum holds, False when it records none (an unsealed file
        read by the migration: only numbers its owner recomputes are vouched for); ``error`` naming the sidecar
        when it was edited after it was saved. Owners call it after their own checks of the numbers,
        whose messages say more."""
        if self.content is False:
            raise error(f"{self.stem.json}: edited after it was saved (its content checksum differs): its numbers "
                        f"are not the ones saved; remove both files to make it again")
        return bool(self.content)

    def require(self, names, error: type[ValueError] = StoreError) -> dict:
        """The arrays (name -> array), which must hold every one of ``names``; else ``error`` naming the file."""
        if self.arrays is None:
            raise error(f"{self.stem.json}: damaged sidecar, it records no arrays")
        missing = set(names) - set(self.arrays)
        if missing:
            raise error(f"{self.stem.npz}: missing arrays {sorted(missing)} (has {sorted(self.arrays)})")
        return self.arrays


def _record(meta: dict, stem: Stem, what: str, error: type[ValueError]) -> dict | None:
    """``meta``'s arrays record in the current layout (None: a JSON-only product), else ``error``."""
    if "arrays" not in meta:
        return None
    record = meta["arrays"]
    if isinstance(record, str):  # a fused result's record before this store: the name, its checksum and compact beside it
        record = {"file": record, "sha256": meta.get("arrays_sha256"),
                  **({"compact": meta["compact"]} if "compact" in meta else {})}
    if not isinstance(record, dict):
        raise error(f"{stem.json}: damaged {what} sidecar, 'arrays' must be the record of its npz, got {record!r}")
    # The arrays are the npz beside the sidecar; a record naming another file (a path elsewhere, a
    # pair renamed) does not describe them.
    if record.get("file") != stem.npz.name:
        raise error(f"{stem.json}: damaged {what} sidecar, its arrays record names {record.get('file')!r}, not "
                    f"{stem.npz.name} beside it")
    sha, shapes = record.get("sha256"), record.get("shapes")
    if not (sha is None or isinstance(sha, str)) or not (shapes is None or isinstance(shapes, dict)):
        raise error(f"{stem.json}: damaged {what} sidecar, its arrays record's checksum or shapes are malformed")
    return record


def _npz_arrays(data: bytes, npz: Path, error: type[ValueError]) -> dict:
    """The arrays in the npz ``data`` (read from ``npz``), every member read; else ``error`` naming the file.

    A killed or interrupted copy leaves an empty or truncated zip, which numpy reports as BadZipFile,
    EOFError or zlib.error without the file's name; bytes that are no zip at all come back as a
    refused pickle (ValueError)."""
    try:
        loaded = np.load(io.BytesIO(data), allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise error(f"{npz}: damaged array file, a bare array instead of an npz archive")
        with loaded:
            return {k: loaded[k] for k in loaded.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as err:
        if isinstance(err, error):
            raise
        raise error(f"{npz}: damaged array file, not a readable npz ({type(err).__name__}: {err})") from None


def read(stem, what: str = "product", error: type[ValueError] = StoreError, *, bare: bool = False,
         unsealed: bool = False) -> Saved:
    """The product saved at ``stem`` (a stem or either file), verified by the load rule (module
    docstring); ``error`` naming the file when it is missing, damaged or mixed.

    Refused (``error``; :class:`Unsealed` for an unsealed one when ``error`` is the default): no
    sidecar (beside an npz: an interrupted save, the sidecar is written last), a sidecar
    that is not a strict JSON object or whose arrays record is malformed, recorded arrays that are
    missing, unreadable, of another SHA-256 or other shapes. An edited sidecar is not refused here
    but reported (:attr:`Saved.content`), so that its owner names a number it contradicts first.
    ``bare``: an npz without a sidecar (or whose sidecar records none) is a product too, its arrays
    unverified (a pool trajectory written by hand). A sidecar without a content checksum (an
    unsealed file, written before sidecars recorded one) is refused unless ``unsealed`` (the
    migration that seals it, :func:`seal`, after its owner has replayed its numbers).
    """
    stem = Stem.of(stem)
    npz, js = stem.npz, stem.json
    sidecar = record = None
    if js.is_file():
        sidecar = read_json(js, f"{what} sidecar", error)
        record = _record(sidecar, stem, what, error)
    elif not npz.is_file():
        raise error(f"no saved {what} at {stem} ({(npz if bare else js).name} not found)")
    elif not bare:
        raise error(f"{npz} has no {js.name} beside it: an interrupted save (the sidecar is written last)")
    content = None if sidecar is None else content_check(sidecar)
    if content is None and sidecar is not None and not unsealed:
        raise _unsealed(js, what, error)
    if record is None and not (bare and npz.is_file()):
        return Saved(stem, sidecar, None, None, None, content)
    try:
        data = npz.read_bytes()
    except FileNotFoundError:
        raise error(f"{js} records {npz.name}, which is missing: its numbers cannot be verified") from None
    except OSError as err:
        raise error(f"{npz}: cannot read this array file ({err.strerror or err})") from None
    sha = hashlib.sha256(data).hexdigest()
    if record is not None and record.get("sha256") is not None and record["sha256"] != sha:
        raise error(f"{npz} is not the array file {js.name} was saved with (checksum differs): an interrupted save or "
                    f"an edit mixed the pair; remove both files to make it again")
    arrays = _npz_arrays(data, npz, error)
    shapes = {k: list(v.shape) for k, v in arrays.items()}
    if record is not None and record.get("shapes") is not None and record["shapes"] != shapes:
        raise error(f"{npz}: array shapes {shapes} do not match the sidecar's {record['shapes']}")
    return Saved(stem, sidecar, record, arrays, sha, content)


def _unsealed(js: Path, what: str, error: type[ValueError]) -> ValueError:
    """The refusal of a sidecar without a content checksum (:class:`Unsealed` where ``error`` is the default)."""
    return (Unsealed if error is StoreError else error)(
        f"{js}: an unsealed {what} (its sidecar records no content checksum: written before sidecars did, or its "
        f"checksum entry was removed): its numbers are not vouched for; if it is your own older result, "
        f"`ditree-gym seal {js.parent}` replays and seals it, else remove both files to make it again")


def sealed(sidecar: dict, path, what: str, error: type[ValueError] = StoreError) -> dict:
    """``sidecar`` (the JSON object read from ``path``, a JSON-only file such as a study manifest) when its
    content checksum holds; else ``error``: unsealed (none recorded) or edited after it was written."""
    content = content_check(sidecar)
    if content is None:
        raise _unsealed(Path(path), what, error)
    if not content:
        raise error(f"{path}: edited after it was saved (its content checksum differs): its numbers are not the "
                    f"ones saved; restore it from the study's copy or remove it")
    return sidecar


def seal(saved: Saved) -> Path:
    """Write the content checksum of an unsealed sidecar (read with ``unsealed=True``), its content
    otherwise unchanged and its npz untouched; returns the sidecar's path. The migration's last step:
    its caller has replayed the product's numbers first (``ditree-gym seal``). Atomic: a reader sees
    the unsealed or the sealed sidecar, never half of one."""
    if saved.sidecar is None or saved.content is not None:
        raise StoreError(f"{saved.stem.json}: only an unsealed sidecar is sealed (it "
                         f"{'is missing' if saved.sidecar is None else 'records a content checksum already'})")
    meta = dict(saved.sidecar)
    meta[SIDECAR_SHA256] = content_sha256(meta)
    write_text(saved.stem.json, json.dumps(meta, indent=2, allow_nan=False) + "\n")
    return saved.stem.json


def reuse(stem, identity: dict, *, stale: str = "refuse", exact: int = 0, what: str = "product") -> Saved | None:
    """The product saved at ``stem`` when it may stand for the one ``identity`` describes; else None (make it).

    The one reuse rule. Nothing there: None. Damaged (:func:`read` refuses it) or edited after it was
    saved: named in a warning, None (it is made again). Unsealed (no content checksum): an
    :class:`Unsealed` error, before anything is made over it. Intact but of another identity
    (:func:`mismatch` with ``exact``): a :class:`ProductClash` with ``stale="refuse"`` (results:
    never overwrite another run's), None with ``stale="redo"`` (derived rows whose identity records
    their inputs). Otherwise the verified pair (:class:`Saved`), for its owner's ``from_saved``.
    """
    stem = Stem.of(stem)
    if not (stem.json.is_file() or stem.npz.is_file()):
        return None
    try:
        saved = read(stem, what)
    except Unsealed:
        raise
    except StoreError as err:
        warnings.warn(f"{err}; it will be made again", stacklevel=2)
        return None
    if saved.content is False:
        warnings.warn(f"{stem.json}: edited after it was saved (its content checksum differs); it will be made again",
                      stacklevel=2)
        return None
    differ = mismatch(identity, saved.sidecar, exact=exact)
    if not differ:
        return saved
    if stale == "redo":
        return None
    raise ProductClash(f"{stem.json} is another job's product ({describe(differ)}); use another output folder or "
                       f"remove it", differ)


__all__ = ["ProductClash", "Saved", "Stem", "StoreError", "describe", "encode", "mismatch", "plain", "read",
           "read_json", "reuse", "seal", "sealed", "Unsealed", "write", "write_encoded"]
