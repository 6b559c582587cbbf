"""Backends: the local pool (crashes isolated), Ray (same records as the pool), the numba lock."""

import fcntl
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import pytest

from adathresh.types import InputError, MissingDependency
from scenarios.backends import Backend, import_ray, run_unordered
from scenarios.closed_loop import run_episodes, run_in_worker
from scenarios.pipeline import EpisodeSpec
from scenarios.records import records_without_wall
from scenarios.warmup import COMPILE_DIR, COMPILE_LOCK, warm_marker
from sim.traffic import TrafficConfig

CRASH, RAISE = 3, 4


def square_or_die(x: int) -> int:
    """x**2, except that 3 kills its process outright and 4 raises."""
    if x == CRASH:
        os._exit(7)
    if x == RAISE:
        raise ValueError("four is right out")
    return x * x


def crashed(item, message):
    return ("crashed", item, message)


def _results(backend, items):
    out = dict(run_unordered(square_or_die, items, backend, crashed))
    assert sorted(out) == list(range(len(items)))  # every run once
    return [out[i] for i in range(len(items))]


def test_a_crashing_run_is_recorded_and_the_others_run_on():
    items = list(range(8))
    results = _results(Backend("local", 2), items)
    for x, result in zip(items, results, strict=True):
        if x == CRASH:
            assert result[:2] == ("crashed", CRASH) and "worker process died" in result[2]
        elif x == RAISE:
            assert result == ("crashed", RAISE, "ValueError: four is right out")
        else:
            assert result == x * x
    # in this process the crash cannot be survived; a raise is recorded the same way
    assert _results(Backend("local", 1), [0, 1, RAISE]) == [0, 1, results[RAISE]]


def test_backend_settings_are_checked():
    for kwargs, match in (
        ({"name": "dask"}, "unknown 'dask'; valid: local, ray"),
        ({"workers": 0}, "--workers"),
        ({"address": "auto"}, "--address: only with --backend ray"),
    ):
        with pytest.raises(InputError, match=match):
            Backend(**kwargs)


def test_a_missing_ray_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(MissingDependency, match=r"pip install 'adathresh\[ray\]'"):
        import_ray()
    with pytest.raises(MissingDependency, match="ray"):
        list(run_unordered(square_or_die, [1], Backend("ray", 1), crashed))


def _specs():
    traffic = TrafficConfig(duration_s=2.0, vehicles_count=10)
    return [
        EpisodeSpec(weather=w, filter=f, seed=s, duration_s=2.0, traffic=traffic)
        for w in ("clear", "rain-10mmh")
        for f in ("paper", "single:0.3")
        for s in (0,)
    ]


def test_ray_records_equal_the_local_pools(tmp_path):
    pytest.importorskip("ray")
    specs = _specs()
    pool = run_episodes(specs, tmp_path / "pool.jsonl", backend=Backend("local", 2))
    ray = run_episodes(specs, tmp_path / "ray.jsonl", backend=Backend("ray", 2))
    assert all(r.ran for r in pool)
    assert records_without_wall(ray) == records_without_wall(pool)
    assert [r.seed for r in ray] == [s.seed for s in specs]  # returned in the order of specs
    # a crash on Ray is recorded too, and the others run on
    out = dict(run_unordered(square_or_die, [2, CRASH, 5], Backend("ray", 2), crashed))
    assert out[0] == 4 and out[2] == 25 and out[1][:2] == ("crashed", CRASH)


def _first_run_while_locked(spec, wait_s: float):
    """Hold the compile lock, start a worker on ``spec``; is it done after ``wait_s``?"""
    COMPILE_DIR.mkdir(exist_ok=True)
    with open(COMPILE_LOCK, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        pool = ProcessPoolExecutor(1, mp_context=get_context("spawn"))
        try:
            future = pool.submit(run_in_worker, spec)
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and not future.done():
                time.sleep(0.1)
            done = future.done()
            fcntl.flock(lock, fcntl.LOCK_UN)
            record = future.result(timeout=120)
        finally:
            pool.shutdown(cancel_futures=True)
    assert record.ran and record.frames == 20
    return done


def test_workers_compile_one_at_a_time_under_the_lock():
    """Without a marker a worker's first episode waits for the lock; with one it does not."""
    pytest.importorskip("numba")
    spec = _specs()[0]
    marker = warm_marker(spec)
    marker.unlink(missing_ok=True)
    assert not _first_run_while_locked(spec, 8.0)  # enough to import and run it several times
    assert marker.exists()  # left by the worker that warmed up
    assert _first_run_while_locked(spec, 60.0)  # the marker says the cache is warm: no wait


def test_on_wait_beats_while_runs_in_other_processes_have_not_finished(monkeypatch):
    import scenarios.backends as backends

    monkeypatch.setattr(backends, "WAIT_S", 0.1)
    beats = []
    results = list(run_unordered(time.sleep, [1.0, 1.0], Backend("local", 2), crashed,
                                 on_wait=lambda: beats.append(1)))  # fmt: skip
    assert sorted(i for i, _ in results) == [0, 1]
    assert len(beats) >= 3  # at 0.1 s a beat, over the second both sleeps last
    # in this process nothing beats: the run itself reports its frames
    serial = []
    list(run_unordered(time.sleep, [0.2], Backend("local", 1), crashed, on_wait=serial.append))
    assert serial == []
