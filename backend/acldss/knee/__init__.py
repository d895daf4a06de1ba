"""The knee engine.

Its force kernel is compiled by numba and cached on disk.  numba keys each cached
function on its own source file only, so a change to a law it calls in another module
would run stale code; the cache therefore lives in a folder named by a hash of every
source file of this package (under ``NUMBA_CACHE_DIR``, else ``~/.cache/acldss/numba``).
"""

import hashlib
import os
from pathlib import Path

import numba

ENGINE_DIGEST = hashlib.sha256(b"".join(p.read_bytes() for p in sorted(Path(__file__).parent.glob("*.py")))
                               ).hexdigest()[:16]
"""A hash of the engine's sources: part of every cache key, so a changed engine never
serves a stale result."""

_base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "acldss", "numba")
numba.config.CACHE_DIR = os.path.join(_base, ENGINE_DIGEST)
