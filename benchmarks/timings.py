"""The benchmark timings the README quotes: rerun them and record them for ``make docs``.

    python -m benchmarks.timings    # or: make docs-timings (then make docs rewrites the README)

writes :data:`scenarios.docs.TIMINGS` (``docs/timings.json``) with the commit and the
machine. Benchmarks import the project, never the reverse: :mod:`scenarios.docs` only
reads the record.
"""

from __future__ import annotations

import importlib
import logging
import sys
from datetime import UTC, datetime

log = logging.getLogger(__name__)

TIMING_MODULES = (
    "bench_raycast",
    "bench_sim",
    "bench_adathresh",
    "bench_export",
    "bench_loop",
    "bench_startup",
)
"""Benchmark modules whose timings the README quotes."""


def measure_timings() -> dict:
    """Run :data:`TIMING_MODULES` and return their record."""
    from benchmarks.__main__ import machine
    from scenarios.manifest import code_version

    results = []
    for name in TIMING_MODULES:
        log.info("running benchmarks.%s", name)
        results += importlib.import_module(f"benchmarks.{name}").run()
    return {
        "code_version": code_version(),
        "machine": machine(),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "results": results,
    }


def main() -> int:
    from adathresh.atomic import write_json_atomic
    from scenarios.docs import TIMINGS

    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stdout)
    write_json_atomic(TIMINGS, measure_timings())
    log.info("wrote %s", TIMINGS)
    return 0


if __name__ == "__main__":
    sys.exit(main())
