"""VirtualTimeLoop holds its clock while executor jobs are in flight, and jumps otherwise."""

from __future__ import annotations

import asyncio
import concurrent.futures
import threading
import time

import pytest

from roboeye.sim.virtual_time import run_virtual


def test_a_timeout_does_not_expire_during_real_work() -> None:
    async def scenario() -> tuple[float, float, str]:
        loop = asyncio.get_running_loop()
        start = loop.time()
        result = await asyncio.wait_for(asyncio.to_thread(_busy, 0.3, "rendered"), 0.05)
        return start, loop.time(), result

    start, end, result = run_virtual(scenario())
    assert result == "rendered"
    assert end - start < 1e-3  # 0.3 s of real work, (almost) no virtual time


def test_timers_wait_for_the_job_then_the_clock_jumps_again() -> None:
    async def scenario() -> tuple[list[str], float]:
        loop = asyncio.get_running_loop()
        order: list[str] = []

        async def timer() -> None:
            await asyncio.sleep(0.01)
            order.append(f"timer at {loop.time():.3f}")

        ticking = asyncio.create_task(timer())
        await asyncio.sleep(0)  # the timer is armed before the job starts
        job = asyncio.create_task(asyncio.to_thread(lambda: time.sleep(0.2)
                                                    or order.append("job done")))
        await asyncio.gather(ticking, job)
        before = time.perf_counter()
        await asyncio.sleep(3600)  # no job: an hour passes at once
        return order, time.perf_counter() - before

    order, real_s = run_virtual(scenario())
    assert order == ["job done", "timer at 0.010"]
    assert real_s < 0.5


def test_many_concurrent_jobs_hold_until_the_last_one_ends() -> None:
    async def scenario() -> tuple[float, list[float]]:
        loop = asyncio.get_running_loop()
        ends: list[float] = []

        def work(seconds: float) -> None:
            time.sleep(seconds)
            ends.append(time.perf_counter())

        woke: list[float] = []

        async def watcher() -> None:
            await asyncio.sleep(0.5)
            woke.append(time.perf_counter())

        watch = asyncio.create_task(watcher())
        await asyncio.sleep(0)
        await asyncio.gather(*(asyncio.to_thread(work, s) for s in (0.05, 0.1, 0.15)))
        await watch
        return loop.time(), [w - max(ends) for w in woke]

    now, lag = run_virtual(scenario())
    assert now == pytest.approx(0.5, abs=1e-3)
    assert lag[0] >= 0  # the watcher's virtual 0.5 s only passed after every job ended


def test_a_cancelled_caller_holds_the_clock_until_the_thread_ends() -> None:
    async def scenario() -> tuple[bool, float]:
        loop = asyncio.get_running_loop()
        finished = threading.Event()

        def work() -> None:
            time.sleep(0.2)
            finished.set()

        task = asyncio.create_task(asyncio.to_thread(work))
        await asyncio.sleep(0)
        await asyncio.sleep(0)  # the thread has picked the job up
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        start = loop.time()
        await asyncio.sleep(1.0)  # cannot jump while the abandoned thread still renders
        return finished.is_set(), loop.time() - start

    finished, slept = run_virtual(scenario())
    assert finished
    assert slept == pytest.approx(1.0, abs=1e-3)


def test_a_job_cancelled_before_it_started_releases_the_clock() -> None:
    async def scenario() -> tuple[int, float]:
        loop = asyncio.get_running_loop()
        with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
            first = loop.run_in_executor(pool, time.sleep, 0.1)
            queued = loop.run_in_executor(pool, time.sleep, 30.0)
            queued.cancel()  # still queued behind `first`: it never runs
            await first
            before = time.perf_counter()
            await asyncio.sleep(600)
            return loop.jobs_in_flight, time.perf_counter() - before  # type: ignore[attr-defined]

    in_flight, real_s = run_virtual(scenario())
    assert in_flight == 0
    assert real_s < 0.5


def test_a_failing_job_releases_the_clock() -> None:
    async def scenario() -> tuple[int, float]:
        loop = asyncio.get_running_loop()
        with pytest.raises(ZeroDivisionError):
            await asyncio.to_thread(lambda: 1 / 0)
        await asyncio.sleep(100)
        return loop.jobs_in_flight, loop.time()  # type: ignore[attr-defined]

    in_flight, now = run_virtual(scenario())
    assert in_flight == 0 and now == pytest.approx(100, abs=1e-3)


def _busy(seconds: float, result: str) -> str:
    time.sleep(seconds)
    return result
