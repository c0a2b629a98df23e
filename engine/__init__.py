"""The runout engine.

Importing the package points Numba's on-disk kernel cache (the ``cache=True`` kernels) at a
per-user folder, before any engine module imports Numba: ``$NUMBA_CACHE_DIR`` when the user
set it, else ``${XDG_CACHE_HOME:-~/.cache}/runout/numba/<key>``, the key a digest of the
engine's sources (``source_key``: a new version never loads an older one's kernels); a folder that cannot be written
falls back to a temporary one, with a warning. The package folder is never written to, so an
installed (read-only, or shared) copy of the engine keeps its compiled kernels per user.

``start_numba()`` lets a run load its cached kernels without Numba's compiler registries (see
its docstring).
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
import warnings
from pathlib import Path


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
        return True
    except OSError:
        return False


def source_key(package: Path | None = None) -> str:
    """A digest of the engine's sources. Numba checks a cached kernel against its own file
    only, not against the kernels and constants it calls from other files (a law table's
    offset, a dispatcher), so the default cache lives in a folder per version of the sources:
    any change to them starts a fresh cache instead of loading stale machine code."""
    package = package or Path(__file__).resolve().parent
    digest = hashlib.sha1()
    for f in sorted(package.glob("*.py")):
        digest.update(f.name.encode())
        digest.update(f.read_bytes())
    return digest.hexdigest()[:12]


def numba_cache_dir() -> Path:
    """The folder of Numba's kernel cache, created if needed (see the module docstring)."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        folder = Path(given).expanduser()
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        folder = Path(base) / "runout" / "numba" / source_key()
    if not _writable(folder):
        uid = os.getuid() if hasattr(os, "getuid") else "user"
        fallback = Path(tempfile.gettempdir()) / f"runout-numba-{uid}" / source_key()
        warnings.warn(f"the Numba cache folder {folder} is not writable; using {fallback}",
                      RuntimeWarning, stacklevel=2)
        folder = fallback if _writable(fallback) else Path(tempfile.mkdtemp(prefix="runout-numba-"))
    return folder


def _set_numba_cache_dir() -> None:
    folder = str(numba_cache_dir())
    os.environ["NUMBA_CACHE_DIR"] = folder
    cfg = sys.modules.get("numba.core.config")
    if cfg is not None:  # numba imported before the engine: its config was read already
        cfg.CACHE_DIR = folder


_set_numba_cache_dir()

def start_numba() -> None:
    """Load cached kernels without Numba's compiler registries. Before it loads a kernel from
    its on-disk cache, Numba refreshes its CPU target: it imports and registers every typing
    and lowering implementation it has (its NumPy, CPython, random, typed-container and
    polynomial modules; ``numba.np.arraymath`` imports scipy.linalg for its BLAS check). Only a
    compilation uses them; running machine code loaded from the cache needs Numba's runtime
    (NRT) started. That refresh was about 0.25 s of CPU of a tiny run's 1 s (the process floor,
    docs/accuracy-vs-cost.md). From the first call on, a cache load starts the runtime and loads
    the kernel, and the registries are left to the first compilation (a cache miss), which
    refreshes the target itself before it types anything (``numba.core.compiler``), so what is
    compiled, and how, is Numba's own. (A kernel whose cached environment names one of those
    modules imports it as it is unpickled, as before: the entrainment kernels import
    ``numba.np.arraymath``.)
    Called by ``engine.scene.build_scene`` (the first step of every run and inspection, so the
    service's workers and sandbox too); idempotent; a no-op where this Numba's cache loader
    lacks the parts it uses (then the loads refresh as before)."""
    from numba.core import caching

    original = caching.Cache.load_overload
    if getattr(original, "_without_registries", False):
        return
    try:
        from numba.core.runtime import rtsys

        parts = (caching.Cache._load_overload, caching.Cache._guard_against_spurious_io_errors, rtsys.initialize)
    except (ImportError, AttributeError):
        return
    del parts

    def load_overload(self, sig, target_context):
        rtsys.initialize(target_context)  # what running the loaded machine code needs of the refresh
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)
        return None  # the guard swallowed a spurious I/O error: Numba compiles, as its own loader does

    load_overload._without_registries = True
    caching.Cache.load_overload = load_overload
