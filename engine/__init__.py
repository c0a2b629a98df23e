"""The runout engine.

Importing the package points Numba's on-disk kernel cache (the ``cache=True`` kernels) at a
per-user folder, before any engine module imports Numba: ``$NUMBA_CACHE_DIR`` when the user
set it, else ``${XDG_CACHE_HOME:-~/.cache}/runout/numba/<key>``, the key a digest of the
engine's sources (``source_key``: a new version never loads an older one's kernels); a folder that cannot be written
falls back to a temporary one, with a warning. The package folder is never written to, so an
installed (read-only, or shared) copy of the engine keeps its compiled kernels per user.

``start_numba()`` sets up Numba's CPU target (its typing and lowering registries) before the
first kernel of a run is loaded, without scipy.linalg (see its docstring).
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

_BLAS = "scipy.linalg.cython_blas"


def start_numba() -> None:
    """Set up Numba's CPU target once, without importing scipy.linalg: the first kernel a
    process loads (compiled or from the cache) makes Numba import its NumPy implementations,
    and one of them (``numba.np.arraymath``) imports ``scipy.linalg.cython_blas`` only to learn
    whether a BLAS exists for the inner product of ``np.convolve`` / ``np.correlate``. That
    import (scipy.linalg, and NumPy's f2py and testing packages that scipy's array API layer
    pulls in) was about 0.23 s of CPU of a 1 s process. It is hidden while the registries
    load, so they take the plain loop for those two functions, which no engine kernel calls
    (asserted by tests/unit/test_import_boundaries.py); the linear algebra itself (``np.dot``,
    ``np.linalg``) imports scipy.linalg when a kernel using it is compiled, as before. Called
    by ``engine.scene.build_scene`` (the first step of every run and inspection); idempotent,
    and a no-op once Numba has loaded its NumPy implementations another way."""
    if "numba.np.arraymath" in sys.modules:
        return
    hide = _BLAS not in sys.modules
    if hide:
        sys.modules[_BLAS] = None  # ``import scipy.linalg.cython_blas`` raises ImportError
    try:
        from numba.core.registry import cpu_target

        cpu_target.target_context.refresh()
    finally:
        if hide and sys.modules.get(_BLAS, 0) is None:
            del sys.modules[_BLAS]
