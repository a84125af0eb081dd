"""The worker protocol (baselines/training/workers.py): commands answered in order, errors
reported without ending the worker, and Background answers: the answer first, then work until
the next command, whose answer is the work's error if the work failed."""

from __future__ import annotations

import multiprocessing as mp
import threading
import time

from baselines.training.workers import Background, serve
import pytest

# the slow tier (make test-fast skips it): training runs, Ray clusters, whole paper runs
pytestmark = pytest.mark.slow


class _Counter:
    def __init__(self, fail_at=None):
        self.done, self.fail_at, self.closed = 0, fail_at, False

    def unit(self) -> bool:
        if self.fail_at is not None and self.done == self.fail_at:
            raise ValueError("the background work failed")
        self.done += 1
        return self.done < 5  # five units, then nothing left

    def close(self):
        self.closed = True


def _handle(obj, cmd, data):
    if cmd == "work":
        return Background("started", obj.unit)
    if cmd == "count":
        return obj.done
    if cmd == "boom":
        raise KeyError(data)
    raise RuntimeError(cmd)




def _serve_in_thread(obj):
    """The parent's end of a pipe served by ``serve`` in a thread, its hello read."""
    parent, child = mp.Pipe()
    spare, _ = mp.Pipe()  # serve closes the parent end it is given: hand it a spare one
    worker = threading.Thread(target=serve, args=(child, spare, lambda: (obj, "hello"), _handle), daemon=True)
    worker.start()
    assert parent.recv() == ("ok", "hello")
    return parent, worker


def _wait_for(obj, done):
    for _ in range(200):
        if obj.done >= done:
            return
        time.sleep(0.005)


def test_background_work_runs_until_there_is_no_more_and_commands_stay_in_order():
    obj = _Counter()
    parent, worker = _serve_in_thread(obj)
    parent.send(("work", None))
    assert parent.recv() == ("ok", "started")  # answered before the work
    _wait_for(obj, 5)
    parent.send(("count", None))
    assert parent.recv() == ("ok", 5)  # the work stopped by itself after five units
    parent.send(("boom", "x"))
    status, exc = parent.recv()
    assert status == "error" and isinstance(exc, KeyError)  # reported, the worker keeps serving
    parent.send(("count", None))
    assert parent.recv() == ("ok", 5)
    parent.send(("close", None))
    worker.join(5)
    assert not worker.is_alive() and obj.closed


def test_a_failed_background_unit_answers_the_next_command():
    obj = _Counter(fail_at=2)
    parent, worker = _serve_in_thread(obj)
    parent.send(("work", None))
    assert parent.recv() == ("ok", "started")
    _wait_for(obj, 2)
    time.sleep(0.05)
    parent.send(("count", None))
    status, exc = parent.recv()
    assert status == "error" and "background work failed" in str(exc)
    parent.send(("count", None))
    assert parent.recv() == ("ok", 2)  # the command the error answered did not run; served again
    parent.send(("close", None))
    worker.join(5)
    assert not worker.is_alive()
