"""The numba warm-up of worker processes: one compile per machine, not one per worker.

Workers compile numba's kernels on first use and cache them on disk
(``cache=True``). When many start at once with a cold cache, each would
compile the same kernels at the same time (about 20 s each for a fog and
vegetation frame). Instead (:func:`warm_up`), the first worker on a machine
to meet a kind of episode (:func:`kernel_kind`) runs a one-frame warm-up of
it under a lock shared by every process there (:data:`COMPILE_LOCK`), then
leaves a marker (:func:`warm_marker`, keyed by the kind, numba's version and
cache directory, and the kernels' source files); workers that find the
marker skip both, and load the cache the first one wrote.
"""

from __future__ import annotations

import fcntl
import hashlib
import importlib.util
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from adathresh.types import InputError
from scenarios.pipeline import ORACLE, EpisodeSpec
from weather import parse_spec

#: The machine-wide lock and markers of the numba warm-up.
COMPILE_DIR = Path(tempfile.gettempdir()) / f"adathresh-numba-{os.getuid()}"
COMPILE_LOCK = COMPILE_DIR / "lock"

#: Packages whose modules hold numba kernels (their sources key the warm-up markers).
_KERNEL_PACKAGES = ("sim", "weather")

#: The kinds this process has warmed (or found warm).
_warm: set = set()


def kernel_kind(spec: EpisodeSpec) -> tuple:
    """What decides which compiled kernels an episode calls: rig, weather effects, detector."""
    try:
        effects = tuple(name for name, _ in parse_spec(spec.weather).effects())
    except InputError:
        effects = ()
    return spec.rig, effects, spec.detector, spec.filter == ORACLE


def warm_marker(spec: EpisodeSpec) -> Path:
    """The file that says this machine's numba cache holds the kernels ``spec``'s kind calls.

    Its name hashes the kind (:func:`kernel_kind`), numba's version and cache
    directory, and the size and modification time of every module of the
    packages with kernels: an edited kernel makes a new marker (numba
    recompiles it then too).
    """
    import numba

    sources = []
    for package in _KERNEL_PACKAGES:
        root = Path(importlib.util.find_spec(package).origin).parent
        sources += [(str(p), p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*.py")]
    key = [kernel_kind(spec), numba.__version__, os.environ.get("NUMBA_CACHE_DIR"), sorted(sources)]
    return COMPILE_DIR / hashlib.sha1(repr(key).encode()).hexdigest()[:20]


def warm_up(spec: EpisodeSpec, one_frame: Callable[[], object]) -> None:
    """Run ``one_frame`` (a one-frame episode of ``spec``'s kind) once per machine and kind.

    Skipped without numba, when this process has seen the kind, and when
    another process left the kind's marker; otherwise under the machine's
    lock, which is released when its file closes.
    """
    kind = kernel_kind(spec)
    if kind in _warm or importlib.util.find_spec("numba") is None:
        return
    marker = warm_marker(spec)
    if not marker.exists():
        COMPILE_DIR.mkdir(exist_ok=True)
        with open(COMPILE_LOCK, "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not marker.exists():  # not warmed by the worker that held the lock
                one_frame()
                marker.touch()
    _warm.add(kind)
