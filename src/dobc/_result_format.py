"""The npz layout `Result.save` writes, and `read`, which loads one and checks it.

An npz is a zip archive of ``.npy`` members, one per key. `Result.save` writes exactly
these, with N the number of samples, nv the joints and nq the configuration's size
(nv ≤ nq ≤ 2 nv: a continuous joint has two coordinates for one velocity):

=================================  ========  ==========
key                                dtype     shape
=================================  ========  ==========
``_magic`` (``"dobc.Result"``)     unicode   ()
``_version`` (`FORMAT_VERSION`)    integer   ()
``t`` (finite, increasing)         floating  (N,)
``q``, ``q_d``                     floating  (N, nq)
``v``, ``v_d``, ``E``, ``tau``      floating  (N, nv)
``d``, ``dhat``                    floating  (N, nv)
``saturated``                      bool      (N, nv)
``diverged``                       bool      ()
``reason``                         unicode   ()
``info`` (JSON of a dict)          unicode   ()
=================================  ========  ==========

`read` takes every size from the members' ``.npy`` headers, checks it against
`MAX_LOAD_BYTES` and against the member's size, and checks every key's dtype and shape
before it reads a single array; the arrays are then read from the members themselves
(no pickles, no `numpy.load`).
"""

from __future__ import annotations

import json
import lzma
import math
import os
import struct
import warnings
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib import format as npy

from . import results
from .errors import InvalidParameterError, RobotFileNotFoundError

#: Each key's dtype: "f" real floating point, "b" bool, "U" a string, "i" an integer.
#: (In the order `Result.save` writes them.)
KINDS = {
    "t": "f", "q": "f", "v": "f", "q_d": "f", "v_d": "f", "E": "f", "tau": "f", "d": "f",
    "dhat": "f", "saturated": "b", "_magic": "U", "_version": "i", "diverged": "b",
    "reason": "U", "info": "U",
}  # fmt: skip
#: Each key's shape, in samples N, configuration size nq and joints nv.
SHAPES = {key: () for key in KINDS} | {"t": ("N",), "q": ("N", "nq"), "q_d": ("N", "nq")}
SHAPES |= {key: ("N", "nv") for key in ("v", "v_d", "E", "tau", "d", "dhat", "saturated")}

_EXPECTED = {
    "f": "real floating point numbers (float64 or another float dtype)",
    "b": "booleans (bool)",
    "U": "a string (unicode)",
    "i": "an integer",
}
_ACCEPTED = {"f": "f", "b": "b", "U": "U", "i": "iu"}

#: What reading a damaged archive or member can raise (turned into one refusal).
_READ_ERRORS = (
    OSError, ValueError, KeyError, EOFError, NotImplementedError, RuntimeError, TypeError,
    IndexError, OverflowError, struct.error, zipfile.BadZipFile, zlib.error, lzma.LZMAError,
)  # fmt: skip

_CHUNK = 1 << 20


@dataclass(frozen=True)
class _Header:
    """What a member's ``.npy`` header states."""

    shape: tuple[int, ...]
    fortran_order: bool
    dtype: np.dtype
    offset: int  # bytes before the data (magic, length, header)

    @property
    def nbytes(self) -> int:
        return math.prod(self.shape) * self.dtype.itemsize


def _refuse(p: Path, what: str) -> InvalidParameterError:
    return InvalidParameterError(f"{p}: {what}: not a Result.save file")


def _mib(n: int) -> str:
    return f"{n / 1024**2:.4g} MiB"


def read(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The fields of the `Result` saved at ``path``, checked against the layout above.

    Raises `InvalidParameterError` naming the file, the key and what was expected for
    anything else (`RobotFileNotFoundError` for a missing file).
    """
    if not isinstance(path, str | os.PathLike):
        raise InvalidParameterError(
            f"path must be a file path (str or os.PathLike), got {type(path).__name__}"
        )
    p = Path(path)
    if not p.is_file():
        raise RobotFileNotFoundError(f"result file not found: {p}")
    if not zipfile.is_zipfile(p):
        raise InvalidParameterError(
            f"{p} is not a readable dobc Result file (not an npz archive, as Result.save writes)"
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # zipfile's duplicate names, numpy's old headers
            with zipfile.ZipFile(p) as zf:
                return _read(p, zf)
    except _READ_ERRORS as exc:
        if isinstance(exc, InvalidParameterError):
            raise
        raise InvalidParameterError(f"{p} is not a readable dobc Result file: {exc}") from exc


def _read(p: Path, zf: zipfile.ZipFile) -> dict[str, Any]:
    members = _members(p, zf)
    # (each header's data must fill its member, so together they stay under the limit)
    headers = {key: _header(p, zf, key, info) for key, info in members.items()}
    if "_magic" not in members or not _fits(headers["_magic"], "_magic"):
        raise InvalidParameterError(f"{p} is not a dobc Result file")
    if _array(p, zf, "_magic", members["_magic"], headers["_magic"])[()] != results._MAGIC:
        raise InvalidParameterError(f"{p} is not a dobc Result file")
    if "_version" not in members or not _fits(headers["_version"], "_version"):
        raise InvalidParameterError(
            f"{p} is not a dobc Result file: _version is not a single integer"
        )
    version = int(_array(p, zf, "_version", members["_version"], headers["_version"])[()])
    if version != results.FORMAT_VERSION:
        raise InvalidParameterError(
            f"{p} has Result format version {version}; this dobc reads"
            f" version {results.FORMAT_VERSION}"
        )
    unknown = sorted(set(members) - set(KINDS))
    if unknown:
        name = members[unknown[0]].filename
        raise _refuse(p, f"it holds {name!r}, which is no key of a Result")
    missing = [key for key in KINDS if key not in members]
    if missing:
        raise _refuse(p, f"it has no {', '.join(missing)} (Result.save writes {', '.join(KINDS)})")
    sizes = _sizes(p, headers)
    arrays = {key: _array(p, zf, key, members[key], headers[key]) for key in KINDS}
    return _fields(p, arrays, sizes)


def _members(p: Path, zf: zipfile.ZipFile) -> dict[str, zipfile.ZipInfo]:
    """The archive's members by key, after the checks of the sizes it states."""
    infos = zf.infolist()
    expanded = sum(m.file_size for m in infos)
    packed = max(sum(m.compress_size for m in infos), 1)
    if expanded > results._RATIO_FROM and expanded > results._MAX_RATIO * packed:
        raise InvalidParameterError(
            f"{p} would expand {expanded / packed:.3g}× to {_mib(expanded)} of arrays, more"
            f" than {results._MAX_RATIO}× its {packed / 1024**2:.3g} MiB: not a Result.save"
            " file (a zip bomb?)"
        )
    if expanded > results.MAX_LOAD_BYTES:
        raise InvalidParameterError(
            f"{p} would expand to {_mib(expanded)} of arrays, more than Result.load reads"
            f" ({results.MAX_LOAD_BYTES / 1024**2:g} MiB, dobc.results.MAX_LOAD_BYTES)"
        )
    members: dict[str, zipfile.ZipInfo] = {}
    for info in infos:
        name = info.filename
        key = name[: -len(".npy")] if name.endswith(".npy") else f"\0{name}"  # no key's
        if key in members:
            raise _refuse(p, f"it holds {name!r} twice")
        members[key] = info
    return members


def _header(p: Path, zf: zipfile.ZipFile, key: str, info: zipfile.ZipInfo) -> _Header:
    """The member's ``.npy`` header, its size checked against the member's."""
    key = info.filename if key.startswith("\0") else key
    with zf.open(info) as fh:
        try:
            head = _read_header(p, key, fh)
        except (ValueError, EOFError, SyntaxError, RecursionError, MemoryError) as exc:
            if isinstance(exc, InvalidParameterError):
                raise
            raise _refuse(p, f"{key} is not a .npy array ({exc})") from None
    if head.dtype.hasobject:
        raise _refuse(
            p,
            f"{key} holds Python objects (Object arrays cannot be loaded when allow_pickle=False)",
        )
    if head.nbytes > results.MAX_LOAD_BYTES:
        raise InvalidParameterError(
            f"{p}: the header of {key} claims an array of shape {head.shape} of {head.dtype},"
            f" {_mib(head.nbytes)}, more than Result.load reads"
            f" ({results.MAX_LOAD_BYTES / 1024**2:g} MiB, dobc.results.MAX_LOAD_BYTES):"
            " not a Result.save file"
        )
    if head.offset + head.nbytes != info.file_size:
        raise _refuse(
            p,
            f"the header of {key} claims {head.nbytes} bytes of data (shape {head.shape} of"
            f" {head.dtype}) but the member holds {info.file_size - head.offset}",
        )
    return head


def _read_header(p: Path, key: str, fh: Any) -> _Header:
    version = npy.read_magic(fh)
    if version == (1, 0):
        shape, fortran_order, dtype = npy.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, fortran_order, dtype = npy.read_array_header_2_0(fh)
    else:
        raise _refuse(p, f"{key} is a .npy of version {version}, not 1.0 or 2.0")
    if not all(type(n) is int and n >= 0 for n in shape):
        raise _refuse(p, f"the header of {key} gives the shape {shape!r}")
    if dtype.itemsize == 0:
        raise _refuse(p, f"the header of {key} gives the dtype {dtype} of no bytes")
    return _Header(tuple(shape), fortran_order, dtype, fh.tell())


def _fits(head: _Header, key: str) -> bool:
    """Whether the header's dtype and number of dimensions are those of ``key``."""
    return head.dtype.kind in _ACCEPTED[KINDS[key]] and len(head.shape) == len(SHAPES[key])


def _sizes(p: Path, headers: dict[str, _Header]) -> dict[str, int]:
    """N, nq and nv, each key's dtype and shape checked against them."""
    for key, head in headers.items():
        kind = KINDS[key]
        if head.dtype.kind not in _ACCEPTED[kind]:
            raise _refuse(p, f"{key} holds {head.dtype}, expected {_EXPECTED[kind]}")
        dims = len(SHAPES[key])
        if len(head.shape) != dims:
            raise _refuse(p, f"{key} has shape {head.shape}, not {dims}-D")
    n = headers["t"].shape[0]
    nq, nv = headers["q"].shape[1], headers["v"].shape[1]
    if nv < 1:
        raise _refuse(p, "v has 0 columns: a Result has at least one joint (nv >= 1)")
    if not nv <= nq <= 2 * nv:
        raise _refuse(
            p, f"q has {nq} columns but v has {nv} (nv = {nv}); expected nv to 2·nv columns"
        )
    sizes = {"N": n, "nq": nq, "nv": nv}
    for key, head in headers.items():
        for axis, (got, name) in enumerate(zip(head.shape, SHAPES[key], strict=True)):
            if got != sizes[name]:
                what = ("rows", "columns")[axis]
                ref = {"N": "t", "nq": "q", "nv": "v"}[name]  # the key that sets the size
                raise _refuse(
                    p,
                    f"{key} has {got} {what} but {ref} has {sizes[name]} ({name} ="
                    f" {sizes[name]}); expected shape {tuple(sizes[s] for s in SHAPES[key])}",
                )
    return sizes


def _array(p: Path, zf: zipfile.ZipFile, key: str, info: zipfile.ZipInfo, head: _Header):
    """The member's array, read as its (already checked) header states."""
    with zf.open(info) as fh:
        if _read_header(p, key, fh) != head:
            raise _refuse(p, f"the header of {key} changed while it was read")
        flat = np.empty(math.prod(head.shape), dtype=head.dtype)  # (aligned, writable)
        view, done = memoryview(flat.view(np.uint8)), 0
        while done < head.nbytes:
            chunk = fh.read(min(_CHUNK, head.nbytes - done))
            if not chunk:
                raise _refuse(p, f"{key} ends after {done} of its {head.nbytes} bytes")
            view[done : done + len(chunk)] = chunk
            done += len(chunk)
        if fh.read(1):  # (reading to the end also checks the member's CRC)
            raise _refuse(p, f"{key} holds more than its header states")
    return flat.reshape(head.shape, order="F" if head.fortran_order else "C")


def _fields(p: Path, arrays: dict[str, np.ndarray], sizes: dict[str, int]) -> dict[str, Any]:
    """The Result's fields from its checked arrays, after the checks of their values."""
    t = arrays["t"]
    bad = ~np.isfinite(t)
    if bad.any():
        k = int(np.argmax(bad))
        raise _refuse(p, f"t[{k}] = {t[k]}: expected finite times [s]")
    if sizes["N"] > 1:
        step = np.diff(t)
        if not (step > 0).all():
            k = int(np.argmax(~(step > 0)))
            raise _refuse(
                p, f"t[{k + 1}] = {t[k + 1]} follows t[{k}] = {t[k]}: expected increasing times"
            )
    try:
        info = json.loads(str(arrays["info"][()]))
    except (ValueError, RecursionError) as exc:
        raise _refuse(p, f"info is not JSON ({exc})") from None
    if not isinstance(info, dict):
        raise _refuse(p, f"info is a JSON {type(info).__name__}, expected a JSON object (a dict)")
    fields: dict[str, Any] = {key: arrays[key] for key in results._ARRAYS}
    fields |= {"diverged": bool(arrays["diverged"][()]), "reason": str(arrays["reason"][()])}
    fields["info"] = info
    return fields
