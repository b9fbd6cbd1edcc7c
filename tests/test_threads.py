"""fruitloc._threads: the per-apple work of a pair on two threads."""

import threading

import pytest

from fruitloc import _threads


def test_map_split_keeps_the_order_and_uses_a_second_thread(monkeypatch):
    monkeypatch.setattr(_threads, "WORKERS", 2)
    names = set()

    def square(x):
        names.add(threading.current_thread().name)
        return x * x

    assert _threads.map_split(square, list(range(9))) == [x * x for x in range(9)]
    assert len(names) == 2
    names.clear()
    assert _threads.map_split(square, [3, 4]) == [9, 16]  # too few to hand over
    assert names == {threading.current_thread().name}
    assert _threads.map_split(square, []) == []


def test_map_split_raises_the_error_of_either_share(monkeypatch):
    monkeypatch.setattr(_threads, "WORKERS", 2)

    def fails_on_odd(x):
        if x % 2:
            raise ValueError(f"odd {x}")
        return x

    with pytest.raises(ValueError, match="odd"):
        _threads.map_split(fails_on_odd, list(range(6)))
