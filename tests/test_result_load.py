"""`Result.load` reads only what `Result.save` writes.

`BAD_ROWS` are crafted files, one per way a file can lie (an id, how the file is made
from a valid save, the error class, a regex of the message): each must be refused with
the error class named (a `DOBCError`), naming the file, in under 5 s, before it
allocates what the file claims. Then the legal edge cases (one sample, no sample, a
diverged run cut short, nq = 2 nv, float32, Fortran order) load back equal, and the
property tests (Hypothesis, the "ci" profile of tests/conftest.py) mutate a valid save —
arrays replaced, dropped or added, bytes flipped, the file truncated, a header rewritten
— and require either a Result that saves to the bytes its own reload saves to, or one
`DOBCError`; for mutations of the arrays, load must succeed exactly when the file is
legal by an independent statement of the layout (`_legal`).
"""

from __future__ import annotations

import ast
import dataclasses
import io
import json
import math
import struct
import time
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import dobc
from dobc import two_link as tl
from dobc.errors import InvalidParameterError, RobotFileNotFoundError

#: Every refusal answers within this [s].
FAST = 5.0

#: The keys `Result.save` writes, in its order.
KEYS = (
    "t", "q", "v", "q_d", "v_d", "E", "tau", "d", "dhat", "saturated", "_magic", "_version",
    "diverged", "reason", "info",
)  # fmt: skip
NV_KEYS = ("v", "v_d", "E", "tau", "d", "dhat", "saturated")
_SCALE = settings.default.max_examples / 50


def fuzz(n: int) -> settings:
    """``n`` examples under the "ci" profile, scaled under others."""
    return settings(
        max_examples=max(1, round(n * _SCALE)),
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )


@dataclass(frozen=True)
class Base:
    """A valid save: the Result, its file's bytes and its arrays by key."""

    result: dobc.Result
    data: bytes
    fields: dict[str, np.ndarray]


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Base:
    arm = dobc.RobotModel.from_urdf(tl.urdf_path("nominal"))
    ctrl = dobc.DampedDOBController(arm, 100.0, 20.0, observer_bandwidth=10.0)
    result = dobc.simulate(arm, ctrl, tl.paper_reference(), 0.05, mode="sampled")
    path = result.save(tmp_path_factory.mktemp("base") / "run.npz")
    with np.load(path) as z:
        fields = {key: z[key] for key in z.files}
    assert tuple(fields) == KEYS and result.t.size == 51 and result.nv == 2
    return Base(result, path.read_bytes(), fields)


# ----------------------------------------------------------------- crafting files
DROP = object()


def _npz(tmp: Path, b: Base, rows: int | None = None, **override) -> Path:
    """The base's arrays (the first ``rows`` samples), ``override`` applied (`DROP`
    drops a key), written uncompressed by numpy."""
    fields = dict(b.fields)
    if rows is not None:
        for key in ("t", "q", "q_d", *NV_KEYS):
            fields[key] = fields[key][:rows]
    for key, value in override.items():
        if value is DROP:
            del fields[key]
        else:
            fields[key] = value
    path = tmp / "crafted.npz"
    np.savez(path, **fields)
    return path


def _npy_header(shape, descr: str, fortran: bool = False, version=(1, 0)) -> bytes:
    """A ``.npy`` header as numpy writes it, stating anything."""
    text = repr({"descr": descr, "fortran_order": fortran, "shape": tuple(shape)})
    body = text.encode("utf8" if version[0] >= 3 else "latin1")
    length = "<H" if version[0] == 1 else "<I"
    prefix = b"\x93NUMPY" + bytes(version)
    body += b" " * (-(len(prefix) + struct.calcsize(length) + len(body) + 1) % 64) + b"\n"
    return prefix + struct.pack(length, len(body)) + body


def _npy_data(member: bytes) -> tuple[tuple, bool, np.dtype, bytes]:
    """A ``.npy`` member's shape, order, dtype and data bytes."""
    fh = io.BytesIO(member)
    np.lib.format.read_magic(fh)
    shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    return shape, fortran, dtype, member[fh.tell() :]


def _rezip(tmp: Path, data: bytes, replace: dict[str, bytes], extra=(), name="crafted.npz"):
    """The zip ``data`` with members replaced (name -> bytes) and ``extra`` (name, bytes)
    members added."""
    path = tmp / name
    with zipfile.ZipFile(io.BytesIO(data)) as src, zipfile.ZipFile(path, "w") as dst:
        for info in src.infolist():
            dst.writestr(info.filename, replace.get(info.filename, src.read(info)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # (a duplicate name, on purpose)
            for member, content in extra:
                dst.writestr(member, content)
    return path


def _lying_header(tmp: Path) -> Path:
    """Under 1 kB: a Result's magic and version, then a member whose header claims
    (2**40, 2) float64 (16 TiB) and which holds 16 bytes."""
    path = tmp / "lies.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("_magic.npy", _npy_bytes(np.array("dobc.Result")))
        zf.writestr("_version.npy", _npy_bytes(np.array(dobc.results.FORMAT_VERSION)))
        zf.writestr("t.npy", _npy_header((2**40, 2), "<f8") + bytes(16))
    assert path.stat().st_size < 1024
    return path


def _npy_bytes(arr: np.ndarray) -> bytes:
    fh = io.BytesIO()
    np.lib.format.write_array(fh, arr, allow_pickle=False)
    return fh.getvalue()


def _header_says(tmp: Path, b: Base, key: str, **kw) -> Path:
    """The base with ``key``'s header rewritten (shape, descr, fortran, version), its data kept."""
    with zipfile.ZipFile(io.BytesIO(b.data)) as zf:
        shape, fortran, dtype, data = _npy_data(zf.read(f"{key}.npy"))
    head = _npy_header(
        kw.get("shape", shape), kw.get("descr", dtype.str), kw.get("fortran", fortran),
        kw.get("version", (1, 0)),
    )  # fmt: skip
    return _rezip(tmp, b.data, {f"{key}.npy": head + data})


def _flip_last_data_byte(tmp: Path, b: Base) -> Path:
    """An uncompressed save with the last byte of t's data flipped (the CRC no longer fits)."""
    path = _npz(tmp, b)
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("t.npy")
    at = info.header_offset  # the local header: 30 bytes, then the name and extra field
    start = at + 30 + int.from_bytes(raw[at + 26 : at + 28], "little")
    start += int.from_bytes(raw[at + 28 : at + 30], "little")
    raw[start + info.file_size - 1] ^= 0xFF
    path.write_bytes(bytes(raw))
    return path


def _times(*t: float) -> np.ndarray:
    return np.array(t, dtype=float)


@dataclass(frozen=True)
class Bad:
    """A crafted file (made from the valid save ``b`` in the folder ``t``) and its refusal."""

    id: str
    make: Callable[[Path, Base], object]
    error: type[Exception]
    message: str


N = "not a Result.save file"
BAD_ROWS = [
    # sizes come from the .npy headers, before anything is allocated
    Bad("header_claims_16_TiB", lambda t, b: _lying_header(t), InvalidParameterError,
        r"the header of t claims an array of shape \(1099511627776, 2\) of float64,"
        r" 1\.678e\+07 MiB, more than Result\.load reads \(2048 MiB"),
    Bad("header_claims_more_than_held", lambda t, b: _header_says(t, b, "q", shape=(99, 2)),
        InvalidParameterError, r"the header of q claims 1584 bytes of data \(shape \(99, 2\) of"
        r" float64\) but the member holds 816: " + N),
    Bad("header_claims_less_than_held", lambda t, b: _header_says(t, b, "q", shape=(51, 1)),
        InvalidParameterError, r"the header of q claims 408 bytes .* holds 816"),
    Bad("header_negative_shape", lambda t, b: _header_says(t, b, "q", shape=(-51, -2)),
        InvalidParameterError, r"the header of q gives the shape \(-51, -2\)"),
    Bad("header_version_3", lambda t, b: _header_says(t, b, "q", version=(3, 0)),
        InvalidParameterError, r"q is a \.npy of version \(3, 0\), not 1\.0 or 2\.0"),
    Bad("header_zero_size_dtype", lambda t, b: _header_says(t, b, "reason", descr="<U0"),
        InvalidParameterError, r"the header of reason gives the dtype <U0"),
    Bad("member_not_npy", lambda t, b: _rezip(t, b.data, {}, [("notes.txt", b"some notes")]),
        InvalidParameterError, r"notes\.txt is not a \.npy array \(the magic string"),
    Bad("member_twice", lambda t, b: _rezip(t, b.data, {}, [("t.npy", _npy_bytes(b.fields["t"]))]),
        InvalidParameterError, r"it holds 't\.npy' twice: " + N),
    Bad("member_crc_wrong", _flip_last_data_byte,
        InvalidParameterError, r"not a readable dobc Result file: Bad CRC-32 for file 't\.npy'"),
    Bad("truncated", lambda t, b: (t / "cut.npz").write_bytes(b.data[: len(b.data) // 2])
        and t / "cut.npz", InvalidParameterError, r"not an npz archive"),
    # shapes: N rows, nq or nv columns
    Bad("q_7_columns", lambda t, b: _npz(t, b, q=np.zeros((51, 7)), q_d=np.zeros((51, 3))),
        InvalidParameterError, r"q has 7 columns but v has 2 \(nv = 2\); expected nv to 2·nv"
        r" columns: " + N),
    Bad("q_1_column", lambda t, b: _npz(t, b, q=np.zeros((51, 1)), q_d=np.zeros((51, 1))),
        InvalidParameterError, r"q has 1 columns but v has 2 \(nv = 2\)"),
    Bad("q_d_3_columns", lambda t, b: _npz(t, b, q_d=np.zeros((51, 3))),
        InvalidParameterError, r"q_d has 3 columns but q has 2 \(nq = 2\); expected shape"
        r" \(51, 2\)"),
    Bad("tau_3_columns", lambda t, b: _npz(t, b, tau=np.zeros((51, 3))),
        InvalidParameterError, r"tau has 3 columns but v has 2 \(nv = 2\)"),
    Bad("E_one_row_short", lambda t, b: _npz(t, b, E=b.fields["E"][:50]),
        InvalidParameterError, r"E has 50 rows but t has 51 \(N = 51\); expected shape \(51, 2\)"),
    Bad("saturated_row_long", lambda t, b: _npz(t, b, saturated=np.zeros((52, 2), bool)),
        InvalidParameterError, r"saturated has 52 rows but t has 51"),
    Bad("nv_0", lambda t, b: _npz(t, b, q=np.zeros((51, 0)), q_d=np.zeros((51, 0)),
        **{k: np.zeros((51, 0), b.fields[k].dtype) for k in NV_KEYS}),
        InvalidParameterError, r"v has 0 columns: a Result has at least one joint \(nv >= 1\)"),
    Bad("t_scalar", lambda t, b: _npz(t, b, t=np.array(1.0)),
        InvalidParameterError, r"t has shape \(\), not 1-D"),
    Bad("t_column", lambda t, b: _npz(t, b, t=b.fields["t"][:, None]),
        InvalidParameterError, r"t has shape \(51, 1\), not 1-D"),
    Bad("q_1_d", lambda t, b: _npz(t, b, q=b.fields["q"][:, 0]),
        InvalidParameterError, r"q has shape \(51,\), not 2-D"),
    # dtypes
    Bad("q_int", lambda t, b: _npz(t, b, q=np.zeros((51, 2), int)),
        InvalidParameterError, r"q holds int64, expected real floating point numbers"),
    Bad("tau_complex", lambda t, b: _npz(t, b, tau=b.fields["tau"] + 0j),
        InvalidParameterError, r"tau holds complex128, expected real floating point"),
    Bad("t_strings", lambda t, b: _npz(t, b, t=b.fields["t"].astype(str)),
        InvalidParameterError, r"t holds <U\d+, expected real floating point"),
    Bad("dhat_objects", lambda t, b: _npz(t, b, dhat=b.fields["dhat"].astype(object)),
        InvalidParameterError, r"dhat holds Python objects \(Object arrays cannot be loaded"
        r" when allow_pickle=False\)"),
    Bad("saturated_float", lambda t, b: _npz(t, b, saturated=np.zeros((51, 2))),
        InvalidParameterError, r"saturated holds float64, expected booleans \(bool\)"),
    Bad("saturated_ints", lambda t, b: _npz(t, b, saturated=np.zeros((51, 2), np.uint8)),
        InvalidParameterError, r"saturated holds uint8, expected booleans"),
    Bad("diverged_string_False", lambda t, b: _npz(t, b, diverged=np.array("False")),
        InvalidParameterError, r"diverged holds <U5, expected booleans \(bool\): " + N),
    Bad("diverged_int", lambda t, b: _npz(t, b, diverged=np.array(1)),
        InvalidParameterError, r"diverged holds int64, expected booleans"),
    Bad("diverged_array", lambda t, b: _npz(t, b, diverged=np.array([False])),
        InvalidParameterError, r"diverged has shape \(1,\), not 0-D"),
    Bad("reason_number", lambda t, b: _npz(t, b, reason=np.array(3.5)),
        InvalidParameterError, r"reason holds float64, expected a string \(unicode\)"),
    Bad("reason_bytes", lambda t, b: _npz(t, b, reason=np.array(b"x")),
        InvalidParameterError, r"reason holds \|S1, expected a string"),
    Bad("info_number", lambda t, b: _npz(t, b, info=np.array(1.0)),
        InvalidParameterError, r"info holds float64, expected a string"),
    Bad("info_not_json", lambda t, b: _npz(t, b, info=np.array("{robot")),
        InvalidParameterError, r"info is not JSON \(Expecting property name"),
    Bad("info_list", lambda t, b: _npz(t, b, info=np.array("[1]")),
        InvalidParameterError, r"info is a JSON list, expected a JSON object \(a dict\)"),
    Bad("info_nested_deep", lambda t, b: _npz(t, b, info=np.array("[" * 10**6)),
        InvalidParameterError, r"info is not JSON"),
    Bad("info_huge_integer", lambda t, b: _npz(t, b, info=np.array('{"a": ' + "9" * 10**5 + "}")),
        InvalidParameterError, r"info is not JSON"),
    # values
    Bad("t_nan_and_inf", lambda t, b: _npz(t, b, 5, t=_times(np.nan, 0, -5, np.inf, 1)),
        InvalidParameterError, r"t\[0\] = nan: expected finite times \[s\]: " + N),
    Bad("t_inf", lambda t, b: _npz(t, b, 3, t=_times(0, 1, np.inf)),
        InvalidParameterError, r"t\[2\] = inf: expected finite times"),
    Bad("t_decreasing", lambda t, b: _npz(t, b, 5, t=_times(0, 1, 0.5, 2, 3)),
        InvalidParameterError, r"t\[2\] = 0\.5 follows t\[1\] = 1\.0: expected increasing times"),
    Bad("t_repeated", lambda t, b: _npz(t, b, 3, t=_times(0, 1, 1)),
        InvalidParameterError, r"t\[2\] = 1\.0 follows t\[1\] = 1\.0"),
    # keys
    Bad("d_missing", lambda t, b: _npz(t, b, d=DROP),
        InvalidParameterError, r"it has no d \(Result\.save writes t, q, .*info\): " + N),
    Bad("key_added", lambda t, b: _npz(t, b, notes=np.array("x")),
        InvalidParameterError, r"it holds 'notes\.npy', which is no key of a Result"),
    Bad("magic_other", lambda t, b: _npz(t, b, _magic=np.array("dobc.Other")),
        InvalidParameterError, r"is not a dobc Result file$"),
    Bad("magic_number", lambda t, b: _npz(t, b, _magic=np.array(1.0)),
        InvalidParameterError, r"is not a dobc Result file$"),
    Bad("magic_missing", lambda t, b: _npz(t, b, _magic=DROP),
        InvalidParameterError, r"is not a dobc Result file$"),
    Bad("version_string", lambda t, b: _npz(t, b, _version=np.array("2")),
        InvalidParameterError, r"_version is not a single integer"),
    Bad("version_1", lambda t, b: _npz(t, b, _version=np.array(1)),
        InvalidParameterError, r"has Result format version 1; this dobc reads version 2"),
    # the path itself
    Bad("missing_file", lambda t, b: t / "none.npz",
        RobotFileNotFoundError, r"result file not found: .*none\.npz"),
    Bad("plain_npy", lambda t, b: (np.save(t / "x.npy", np.zeros(3)), t / "x.npy")[1],
        InvalidParameterError, r"not an npz archive"),
]  # fmt: skip


@pytest.mark.parametrize("row", BAD_ROWS, ids=[r.id for r in BAD_ROWS])
def test_load_refuses_a_file_that_is_not_what_it_claims(row: Bad, base, tmp_path):
    path = row.make(tmp_path, base)
    start = time.perf_counter()
    with pytest.raises(row.error, match=row.message) as info:
        dobc.Result.load(path)
    assert time.perf_counter() - start < FAST
    assert isinstance(info.value, dobc.DOBCError)
    assert str(path) in str(info.value)


def test_the_path_must_be_a_path():
    with pytest.raises(InvalidParameterError, match=r"path must be a file path .*got NoneType"):
        dobc.Result.load(None)


# ----------------------------------------------------------------- legal files
def _cut(r: dobc.Result, n: int, **change) -> dobc.Result:
    arrays = {k: getattr(r, k)[:n] for k in ("t", "q", "v", "q_d", "v_d", "E", "tau", "d")}
    return dataclasses.replace(r, **arrays, dhat=r.dhat[:n], saturated=r.saturated[:n], **change)


def _continuous_joints(r: dobc.Result) -> dobc.Result:
    """nq = 2 nv: q holds (cos θ, sin θ) per joint."""

    def pairs(q):
        return np.column_stack([np.cos(q[:, 0]), np.sin(q[:, 0]), np.cos(q[:, 1]), np.sin(q[:, 1])])

    return dataclasses.replace(r, q=pairs(r.q), q_d=pairs(r.q_d))


LEGAL = {
    "as_simulated": lambda r: r,
    "one_sample": lambda r: _cut(r, 1),
    "no_sample": lambda r: _cut(r, 0, diverged=True, reason="t = 0 s: non-finite state"),
    "diverged_short_with_nan": lambda r: _cut(
        dataclasses.replace(r, q=np.where(r.t[:, None] > 0.02, np.nan, r.q)), 30, diverged=True,
        reason="t = 0.03 s: non-finite state",
    ),
    "nq_2nv": _continuous_joints,
    "float32": lambda r: dataclasses.replace(r, t=r.t.astype(np.float32), E=r.E.astype("f4")),
    "big_endian": lambda r: dataclasses.replace(r, tau=r.tau.astype(">f8")),
    "fortran_order": lambda r: dataclasses.replace(r, q=np.asfortranarray(r.q)),
    "unicode_reason_and_info": lambda r: dataclasses.replace(
        r, diverged=True, reason="t = 1 s: |v| > 1e3 rad/s — ω", info={"note": "τ ≤ 5 N·m"}
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(LEGAL))
def test_every_legal_result_loads_back_equal(case, base, tmp_path):
    r = LEGAL[case](base.result)
    back = dobc.Result.load(r.save(tmp_path / "r.npz"))
    for key in dobc.results._ARRAYS:
        assert np.array_equal(getattr(back, key), getattr(r, key), equal_nan=True), key
        assert getattr(back, key).dtype == getattr(r, key).dtype, key
    assert (back.diverged, back.reason) == (r.diverged, r.reason)
    assert back.verdict == r.verdict and back.info == r.info
    assert back.save(tmp_path / "again.npz").read_bytes() == (tmp_path / "r.npz").read_bytes()


def test_save_is_byte_deterministic(base, tmp_path):
    """(What the round-trip property below relies on.)"""
    first = base.result.save(tmp_path / "a.npz").read_bytes()
    time.sleep(2.1)  # zip timestamps have a 2 s resolution
    assert base.result.save(tmp_path / "b.npz").read_bytes() == first == base.data


# ----------------------------------------------------------------- properties
def _legal(fields: dict[str, np.ndarray]) -> bool:
    """Whether ``fields`` is what Result.save writes, stated independently of dobc."""
    if set(fields) != set(KEYS):
        return False
    a = {k: np.asarray(v) for k, v in fields.items()}
    if any(v.dtype.hasobject for v in a.values()):
        return False
    kinds = {"t": "f", "q": "f", "q_d": "f", "_magic": "U", "_version": "iu", "reason": "U"}
    kinds |= {"info": "U", "diverged": "b", "saturated": "b"}
    kinds |= {k: "f" for k in NV_KEYS if k != "saturated"}
    if any(a[k].dtype.kind not in kind for k, kind in kinds.items()):
        return False
    scalars = ("_magic", "_version", "diverged", "reason", "info")
    if any(a[k].ndim != 0 for k in scalars) or a["t"].ndim != 1:
        return False
    if any(a[k].ndim != 2 for k in ("q", "q_d", *NV_KEYS)):
        return False
    if a["_magic"][()] != "dobc.Result" or a["_version"][()] != 2:
        return False
    n, nq, nv = a["t"].shape[0], a["q"].shape[1], a["v"].shape[1]
    if not 1 <= nv <= nq <= 2 * nv or a["q_d"].shape != (n, nq):
        return False
    if any(a[k].shape != (n, nv) for k in NV_KEYS) or a["q"].shape[0] != n:
        return False
    if not np.isfinite(a["t"]).all() or not (np.diff(a["t"]) > 0).all():
        return False
    try:
        return isinstance(json.loads(str(a["info"][()])), dict)
    except (ValueError, RecursionError):
        return False


def _outcome(path: Path, folder: Path) -> dobc.Result | None:
    """Load ``path``: either a Result that re-saves to what its own reload re-saves to, or
    one DOBCError naming the file (None); any other exception fails the test."""
    start = time.perf_counter()
    try:
        r = dobc.Result.load(path)
    except dobc.DOBCError as exc:
        assert time.perf_counter() - start < FAST
        assert str(path) in str(exc)
        return None
    b2 = r.save(folder / "p2.npz").read_bytes()
    b3 = dobc.Result.load(folder / "p2.npz").save(folder / "p3.npz").read_bytes()
    assert b2 == b3
    return r


DTYPES = st.sampled_from(["<f8", ">f8", "<f4", "<f2", "<i8", "<u1", "?", "<c16", "<U3", "|S2", "O"])
FLOATS = st.one_of(
    st.sampled_from([0.0, -0.0, 1.0, 1e300, -1e-300, math.nan, math.inf, -math.inf]),
    st.floats(allow_nan=True, allow_infinity=True),
)
SHAPES = st.one_of(
    hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4),
    st.tuples(st.sampled_from([0, 1, 50, 51, 52])),
    st.tuples(st.sampled_from([0, 1, 50, 51, 52]), st.integers(0, 5)),
)


@st.composite
def replacement(draw, like: np.ndarray) -> np.ndarray:
    """An array for a key whose saved value is ``like``: new values (often), another
    dtype, another shape, or both."""
    how = draw(st.sampled_from(["values", "values", "increasing", "dtype", "shape", "both"]))
    shape = like.shape if how in ("values", "increasing", "dtype") else draw(SHAPES)
    dtype = like.dtype if how in ("values", "increasing", "shape") else np.dtype(draw(DTYPES))
    if dtype.hasobject:
        return np.full(shape, None, dtype=object)
    if how == "increasing" and dtype.kind == "f" and like.ndim == 1:
        steps = draw(hnp.arrays(np.float64, like.shape, elements=st.floats(1e-6, 1.0)))
        return like + np.cumsum(steps)
    elements = FLOATS if dtype == np.float64 else None  # (numpy's own for the others)
    return draw(hnp.arrays(dtype, shape, elements=elements))


@st.composite
def mutated_fields(draw, fields: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = dict(fields)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["replace", "replace", "replace", "drop", "add"]))
        if op == "replace":
            key = draw(st.sampled_from(KEYS))
            out[key] = draw(replacement(fields[key]))
        elif op == "drop" and out:
            out.pop(draw(st.sampled_from(sorted(out))))
        else:
            name = draw(st.sampled_from(["extra", "T", "_magic2", "q_d2"]))
            out[name] = draw(replacement(fields["t"]))
    return out


@fuzz(150)
@given(data=st.data())
def test_mutated_arrays_load_exactly_when_legal(base, tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("arrays", numbered=True)
    fields = data.draw(mutated_fields(base.fields), label="fields")
    path = folder / "m.npz"
    (np.savez_compressed if data.draw(st.booleans(), label="compressed") else np.savez)(
        path, **fields
    )
    r = _outcome(path, folder)
    event("loaded" if r is not None else "refused")
    assert (r is not None) == _legal(fields)
    if r is not None:
        for key in dobc.results._ARRAYS:
            assert np.array_equal(getattr(r, key), fields[key], equal_nan=True)
            assert getattr(r, key).dtype == fields[key].dtype
        assert r.diverged is bool(fields["diverged"]) and r.reason == str(fields["reason"])
        assert r.info == json.loads(str(fields["info"]))


@fuzz(150)
@given(
    flips=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), max_size=4),
    keep=st.one_of(st.none(), st.floats(0, 1)),
)
def test_damaged_bytes_load_or_refuse(base, tmp_path_factory, flips, keep):
    folder = tmp_path_factory.mktemp("bytes", numbered=True)
    raw = bytearray(base.data)
    for where, mask in flips:
        raw[int(where * len(raw))] ^= mask
    if keep is not None:
        raw = raw[: int(keep * len(raw))]
    path = folder / "m.npz"
    path.write_bytes(bytes(raw))
    r = _outcome(path, folder)
    event("loaded" if r is not None else "refused")
    if r is not None and not flips and keep is None:
        assert r == base.result


@fuzz(100)
@given(
    key=st.sampled_from(KEYS),
    shape=st.one_of(st.none(), SHAPES, st.just((2**40, 2)), st.just((-1,))),
    descr=st.one_of(st.none(), DTYPES.map(lambda d: np.dtype(d).str), st.just("<U0")),
    fortran=st.one_of(st.none(), st.booleans()),
    version=st.sampled_from([(1, 0), (1, 0), (2, 0), (3, 0), (9, 9)]),
)
def test_rewritten_headers_load_or_refuse(base, tmp_path_factory, key, shape, descr, fortran,
                                          version):  # fmt: skip
    folder = tmp_path_factory.mktemp("headers", numbered=True)
    kw = {"version": version} | {
        k: v for k, v in (("shape", shape), ("descr", descr), ("fortran", fortran)) if v is not None
    }
    path = _header_says(folder, base, key, **kw)
    r = _outcome(path, folder)
    event("loaded" if r is not None else "refused")
    if r is not None:
        assert _legal({k: getattr(r, k) for k in dobc.results._ARRAYS} | _scalars(r))


def _scalars(r: dobc.Result) -> dict[str, np.ndarray]:
    return {
        "_magic": np.array("dobc.Result"), "_version": np.array(2),
        "diverged": np.array(r.diverged), "reason": np.array(r.reason),
        "info": np.array(json.dumps(r.info)),
    }  # fmt: skip


def test_the_crafted_header_is_what_numpy_reads(tmp_path):
    """(The helper `_npy_header` states what numpy then reads back.)"""
    head = _npy_header((3, 2), "<f4", True)
    assert len(head) % 64 == 0
    fh = io.BytesIO(head)
    assert np.lib.format.read_magic(fh) == (1, 0)
    assert np.lib.format.read_array_header_1_0(fh) == ((3, 2), True, np.dtype("<f4"))
    assert ast.literal_eval(head[10:].decode())["shape"] == (3, 2)
