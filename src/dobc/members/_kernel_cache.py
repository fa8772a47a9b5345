"""The compiled kernels of member pairs, cached on disk across processes.

numba caches a function it compiles with ``cache=True`` beside the file the function is
written in. A pair's step (`dobc.members.compile.kernel_source`) and its lockstep kernels
(`dobc.members.lanes`) are generated source, so `load` writes each into a real module
file of a cache directory (`directory`) and imports it from there: numba keeps the
machine code of the kernel — the member's functions it calls included — in that
directory's ``__pycache__``, and a later process loads it instead of compiling.

A file is named by a hash of everything its compiled code depends on: its text (the
generated source, the members' import paths), the code of each member function it calls
and of what those read from their module (`fingerprint`), the signatures, and the
versions of Python, numpy, numba and dobc. A member changed since gets a new file; old
files are never read again (delete the directory freely). The member's functions are
imported in the file by their path (``module`` + qualified name, `member`), so a member
is cached only where that path leads back to it (not one defined in ``__main__``, a
notebook, a function, or a lambda): elsewhere, and where the directory is not writable,
`load` returns None and the caller compiles in memory, as without a cache.
"""

from __future__ import annotations

import builtins
import hashlib
import importlib
import importlib.util
import os
import sys
import tempfile
import threading
import types as pytypes
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

#: The environment variable naming the cache directory (its ``kernels`` subfolder holds
#: the files); unset or empty: ``$XDG_CACHE_HOME/dobc``, else ``~/.cache/dobc``.
ENV = "DOBC_CACHE_DIR"

#: How a cached module's file compiles its kernels (as in memory, and cached).
CACHED = 'cache=True, nogil=True, error_model="numpy"'

#: The prefix of the private names the cached modules take in `sys.modules`.
PREFIX = "_dobc_kernel_"

_writable: dict[str, bool] = {}  # each directory's check, once a process
_lock = threading.RLock()  # (a module is in sys.modules before its file has run)


def directory() -> Path | None:
    """The directory of the cached kernels, created; None if it cannot be written (or
    its ``__pycache__``, where numba writes)."""
    chosen = os.environ.get(ENV, "").strip()
    try:
        if chosen:
            root = Path(chosen).expanduser()
        elif os.environ.get("XDG_CACHE_HOME", "").strip():
            root = Path(os.environ["XDG_CACHE_HOME"].strip()).expanduser() / "dobc"
        else:
            root = Path.home() / ".cache" / "dobc"
    except (RuntimeError, KeyError, OSError):  # no home directory
        return None
    path = root / "kernels"
    key = str(path)
    if key not in _writable:
        try:
            for d in (path, path / "__pycache__"):
                d.mkdir(parents=True, exist_ok=True)
                tempfile.TemporaryFile(dir=d).close()
            _writable[key] = True
        except OSError:
            _writable[key] = False
    return path if _writable[key] else None


def signature(name: str) -> Any:
    """The one signature each generated kernel is compiled for: ``"step"`` (as
    `dobc._jit`'s step kernel), ``"lockstep"``, ``"actuate"``, ``"record"``."""
    from numba import types

    f8, i8 = types.float64, types.int64
    vec = types.Array(f8, 1, "A", readonly=True)
    if name == "step":
        mat = types.Array(f8, 2, "A", readonly=True)
        table = types.Array(f8, 2, "C")
        flags = types.Array(i8, 1, "C", readonly=True)
        return i8(vec, vec, vec, vec, vec, mat, mat, vec, table, mat, flags)
    lanes2, lanes3 = types.Array(f8, 2, "C"), types.Array(f8, 3, "C")
    lanes3_ro = types.Array(f8, 3, "C", readonly=True)
    ints = types.Array(i8, 1, "C")
    iflags = types.Array(i8, 2, "C", readonly=True)
    addresses = types.Array(types.intp, 2, "C", readonly=True)
    sat = types.Array(types.boolean, 2, "C")
    if name == "lockstep":
        return i8(i8, ints, lanes3, lanes3, lanes3, lanes3, lanes3, addresses, lanes3,
                  lanes3_ro, iflags, ints, f8, ints)  # fmt: skip
    if name == "actuate":
        return i8(lanes3, lanes3_ro, iflags, addresses, vec, types.boolean, ints, lanes2, sat)
    if name == "record":
        sat3 = types.Array(types.boolean, 3, "C")
        return i8(i8, ints, lanes3, lanes2, addresses, lanes3, lanes3, lanes3, sat, sat3, i8)
    raise KeyError(name)


# ------------------------------------------------------------------ the members
def njitted(fn: Callable[..., Any]) -> Any:
    """``fn`` made callable from compiled code (one dispatcher a function and process,
    shared by every kernel that calls it; compiled only where a kernel is)."""
    from .compile import _njitted

    if fn not in _njitted:
        import numba

        _njitted[fn] = numba.njit(nogil=True, error_model="numpy")(fn)
    return _njitted[fn]


def import_path(fn: Callable[..., Any]) -> tuple[str, str] | None:
    """(module, qualified name) that lead back to ``fn`` in this process, or None (a
    function of ``__main__``, of a class defined in a function, a lambda, …)."""
    module, qualname = getattr(fn, "__module__", None), getattr(fn, "__qualname__", None)
    if not isinstance(module, str) or not isinstance(qualname, str):
        return None
    if module in ("__main__", "__mp_main__") or "<" in qualname:
        return None
    obj: Any = sys.modules.get(module)
    if obj is None or not getattr(obj, "__file__", None):
        return None
    try:
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        return None
    return (module, qualname) if obj is fn else None


def member(module: str, qualname: str) -> Any:
    """The member function at ``module`` + ``qualname``, made callable from compiled code
    (what a cached module's file calls)."""
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return njitted(obj)


def fingerprint(obj: Any, _seen: set[int] | None = None) -> str | None:
    """What numba compiles of ``obj`` — a function's code (its bytecode, constants and
    names, not its text: a module edited since it was imported still runs the old
    code) and the values it reads from its module, which numba freezes — as a string,
    or None if one of those values is not one it can state (the kernel is then not
    cached)."""
    seen = set() if _seen is None else _seen
    if isinstance(obj, bool | int | float | complex | str | bytes | type(None)):
        return f"{type(obj).__name__}:{obj!r}"
    if isinstance(obj, tuple):
        parts = [fingerprint(x, seen) for x in obj]
        return None if any(p is None for p in parts) else f"({','.join(parts)})"  # type: ignore[arg-type]
    if isinstance(obj, pytypes.ModuleType):
        return f"module:{obj.__name__}"
    py_func = getattr(obj, "py_func", None)  # a numba dispatcher
    if isinstance(py_func, pytypes.FunctionType):
        obj = py_func
    if isinstance(obj, pytypes.FunctionType):
        if id(obj) in seen:
            return f"function:{obj.__module__}:{obj.__qualname__}"
        seen.add(id(obj))
        if obj.__closure__:
            return None
        names: list[str] = []
        code = _code(obj.__code__, names)
        parts = [f"function:{code}"]
        for name in sorted(set(names)):
            if name in obj.__globals__:
                value = fingerprint(obj.__globals__[name], seen)
                if value is None:
                    return None
                parts.append(f"{name}={value}")
            elif hasattr(builtins, name):
                parts.append(f"{name}=builtin")
        return "|".join(parts)
    if isinstance(obj, pytypes.BuiltinFunctionType):
        return f"builtin:{getattr(obj, '__module__', None)}:{obj.__qualname__}"
    try:
        import numpy as np
    except ImportError:  # pragma: no cover - numpy is a dependency
        return None
    if isinstance(obj, np.ufunc):
        return f"ufunc:{obj.__name__}"
    if isinstance(obj, np.ndarray):
        data = hashlib.sha256(np.ascontiguousarray(obj).tobytes()).hexdigest()
        return f"array:{obj.dtype.str}:{obj.shape}:{data}"
    if isinstance(obj, np.generic):
        return f"{obj.dtype.str}:{obj!r}"
    return None


def code(fn: Callable[..., Any]) -> str:
    """A function's code alone (`fingerprint` without the values it reads)."""
    return _code(fn.__code__, [])


def _code(code: pytypes.CodeType, names: list[str]) -> str:
    """A code object's bytecode, constants (nested code recursively) and names; the
    names it reads collected in ``names``."""
    names.extend(code.co_names)
    consts = []
    for c in code.co_consts:
        if isinstance(c, pytypes.CodeType):
            consts.append(f"code[{_code(c, names)}]")
        elif isinstance(c, frozenset):
            consts.append(repr(sorted(c, key=repr)))
        else:
            consts.append(repr(c))
    fields = (
        code.co_code.hex(),
        ",".join(consts),
        ",".join(code.co_names),
        ",".join(code.co_varnames),
        ",".join(code.co_freevars),
        str(code.co_argcount),
        str(code.co_flags),
        getattr(code, "co_exceptiontable", b"").hex(),
    )
    return ";".join(fields)


# ------------------------------------------------------------------ the files
def _environment() -> str:
    import numba
    import numpy as np

    from .. import __version__

    versions = (sys.version, np.__version__, numba.__version__, __version__)
    return "python {}; numpy {}; numba {}; dobc {}".format(*versions)


def _write(path: Path, text: str) -> bool:
    """``text`` into ``path`` (atomically: sweep workers may race), unless it holds it."""
    try:
        if path.is_file() and path.read_text(encoding="utf-8") == text:
            return True
    except (OSError, UnicodeDecodeError):
        pass
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=".tmp")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o644)  # (mkstemp's 0o600 would keep other users' processes out)
        os.replace(tmp, path)
        return True
    except OSError:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        return False


def load(
    kind: str,
    text: str,
    functions: Iterable[Callable[..., Any] | str],
    signatures: Iterable[str],
) -> pytypes.ModuleType | None:
    """The module of ``text`` (the source of one or more kernels, each compiled by numba
    with ``cache=True`` and one of `signature`'s ``signatures``), imported from its file
    in `directory`, which numba's cache lives beside; ``functions``: the member functions
    its compiled code depends on besides its text (or a string standing for other code,
    e.g. `code` of one of dobc's).

    None where it cannot be cached (the directory not writable, a function without a
    `fingerprint`): the caller compiles in memory. A numba error compiling it is raised
    (the member cannot be compiled); any other error (the file's imports, a cache
    numba cannot read) gives None."""
    parts = [kind, _environment(), text]
    parts += [str(signature(s)) for s in signatures]
    for fn in functions:
        fp = fn if isinstance(fn, str) else fingerprint(fn)
        if fp is None:
            return None
        parts.append(fp)
    digest = hashlib.sha256("\0".join(parts).encode("utf-8")).hexdigest()[:24]
    stem = f"{kind}_{digest}"
    with _lock:
        return _import(PREFIX + stem, stem, text)


def _import(name: str, stem: str, text: str) -> pytypes.ModuleType | None:
    """`load`'s module ``name``: its file ``stem``.py written (with ``text``) and run."""
    from numba.core.errors import NumbaError

    if name in sys.modules:
        return sys.modules[name]
    where = directory()
    if where is None:
        return None
    path = where / f"{stem}.py"
    if not _write(path, text):
        return None
    try:
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            return None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            sys.modules.pop(name, None)
            raise
    except NumbaError:
        raise
    except Exception:
        return None
    return module


def loaded(name: str) -> pytypes.ModuleType:
    """The cached module ``name`` (`PREFIX` + its file's stem), imported already."""
    return sys.modules[name]


def header(what: str) -> list[str]:
    """The first lines of a cached module's file."""
    from .. import __version__

    return [
        f'"""{what}.',
        "",
        f"Generated by dobc {__version__} (dobc.members._kernel_cache); numba keeps its machine",
        'code in ./__pycache__. Delete freely: dobc writes it again when needed."""',
        "",
    ]
