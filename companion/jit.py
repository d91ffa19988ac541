"""One source for each law, two ways to run it.

A law (a plant derivative, a thrust curve, a controller's update) is a plain function of floats,
tuples and indexable arrays. CPython runs it as it is: the companion and the scalar engine call it
directly, and nothing here is imported on their hot path. The compiled engines (``sitl.fast``) hand
the very same function objects to numba, which compiles them into their kernels: there is no
second copy of an equation to drift.

``@law`` only records the function; numba is imported when a compiled engine asks for it
(``compile_laws``), so a companion without numba starts as fast as before and a machine without
it keeps every scalar path. Numba's own cache checks only the file of the kernel it caches, not
the files of the laws the kernel calls; ``cache_dir`` therefore names the cache after a hash of
every law's source, so an edited law can never run from a stale compiled kernel.
"""

from __future__ import annotations

import hashlib
import inspect
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

_LAWS: list[Callable[..., Any]] = []
_REGISTERED: set[int] = set()

INSTALL_HINT = "pip install 'aerial-manipulator-ftc[fast]' (or: pip install numba)"
DISABLE_ENV = "AM_NO_JIT"  # set to 1: every engine stays on the CPython path


def law(fn: F) -> F:
    """Mark ``fn`` as a law that compiled kernels may call (returns ``fn`` unchanged)."""
    _LAWS.append(fn)
    return fn


def disabled() -> bool:
    """True when the user asked for the CPython path (``AM_NO_JIT=1``)."""
    return os.environ.get(DISABLE_ENV, "").strip() not in ("", "0")


def available() -> bool:
    """True when numba can be imported and the compiled engines are not disabled."""
    if disabled():
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def require() -> Any:
    """The numba module, with every law registered; a clear error when it cannot be had."""
    if disabled():
        raise RuntimeError(f"compiled engines are disabled ({DISABLE_ENV}={os.environ[DISABLE_ENV]})")
    try:
        import numba
    except ImportError as exc:
        raise RuntimeError(f"the compiled engine needs numba, which is not installed: {INSTALL_HINT}") from exc
    compile_laws()
    return numba


def compile_laws() -> None:
    """Let numba compile calls to every recorded law (idempotent)."""
    from numba.extending import register_jitable

    numba_cache_dir()
    for fn in _LAWS:
        if id(fn) not in _REGISTERED:
            register_jitable(fn)
            _REGISTERED.add(id(fn))


def laws_digest() -> str:
    """A hash of every recorded law's source and of the kernels' modules (12 hex digits)."""
    h = hashlib.sha256()
    files = sorted({inspect.getsourcefile(fn) or "" for fn in _LAWS})
    for f in files:
        if f:
            h.update(Path(f).read_bytes())
    return h.hexdigest()[:12]


def numba_cache_dir() -> Path:
    """Where compiled kernels are cached: ``$AM_JIT_CACHE`` or ~/.cache/aerial-manipulator/numba,
    one folder per law digest (see the module docstring). Set before a kernel is first compiled."""
    import numba

    base = Path(os.environ.get("AM_JIT_CACHE", Path.home() / ".cache" / "aerial-manipulator" / "numba"))
    d = base / laws_digest()
    d.mkdir(parents=True, exist_ok=True)
    numba.config.CACHE_DIR = str(d)  # type: ignore[attr-defined]
    return d


def kernel(fn: F) -> F:
    """Compile a kernel (a driver loop that calls laws) with numba, cached (see ``numba_cache_dir``)."""
    numba = require()
    return numba.njit(cache=True)(fn)
