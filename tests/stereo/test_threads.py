"""Work split over two threads: halves of about equal work, outputs back in item order."""

import numpy as np

from fruitloc.stereo._threads import THREADED_ITEMS, _two_cores, both, halves, run_split


def test_halves_balance_the_work_and_keep_every_item_once():
    work = np.array([9.0, 1, 1, 1, 4, 4, 2, 2])
    first, second = halves(work)
    assert sorted(np.concatenate([first, second]).tolist()) == list(range(len(work)))
    assert list(first) == sorted(first) and list(second) == sorted(second)
    assert work[first].sum() == work[second].sum() == 12


def test_run_split_gives_each_items_rows_in_order_on_two_threads():
    import threading

    seen = set()

    def run(rows):
        seen.add(threading.get_ident())
        return rows * 10, np.column_stack([rows, -rows]).astype(float)

    for n in (0, 1, THREADED_ITEMS - 1, THREADED_ITEMS, 9):
        tens, pairs = run_split(run, np.arange(n, dtype=float) + 1)
        assert tens.tolist() == [10 * k for k in range(n)]
        assert pairs.tolist() == [[k, -k] for k in range(n)]
    assert len(seen) == (2 if _two_cores() else 1)


def test_both_returns_both_results_in_order():
    assert both(lambda: "first", lambda: "second") == ("first", "second")


def test_one_core_runs_everything_here(monkeypatch):
    import threading

    from fruitloc.stereo import _threads

    monkeypatch.setattr(_threads, "_two_cores", lambda: False)
    seen = set()

    def run(rows):
        seen.add(threading.get_ident())
        return (rows,)

    assert run_split(run, np.ones(9))[0].tolist() == list(range(9))
    assert seen == {threading.get_ident()}
