"""parallel_map: the same results in the same order in one process or in a pool."""

from __future__ import annotations

import torch

from keytween.parallel import parallel_map


def _square_and_threads(x: int) -> tuple[int, int]:
    return x * x, torch.get_num_threads()


def test_results_in_order_and_one_thread_per_worker():
    tasks = [(x,) for x in range(7)]
    before = torch.get_num_threads()
    inline = list(parallel_map(_square_and_threads, tasks, workers=1))
    pooled = list(parallel_map(_square_and_threads, tasks, workers=2))
    assert [value for value, _ in inline] == [value for value, _ in pooled] == [x * x for x in range(7)]
    assert {threads for _, threads in pooled} == {1}  # workers do not oversubscribe the cores
    assert torch.get_num_threads() == before  # the caller's own thread count is left alone
    assert list(parallel_map(_square_and_threads, [], workers=2)) == []
