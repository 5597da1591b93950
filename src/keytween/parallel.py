"""Running one function over many tasks in worker processes, with results in order.

Fork where it is safe (Linux, as torch's DataLoader does: no `if __name__ == "__main__"` guard needed in
the caller's script, and it starts at once); spawn elsewhere. Each worker uses one torch thread, so
that N workers do not oversubscribe N cores. A worker exits when the process that started it is gone
(exit_with_parent): a pool's workers otherwise outlive a parent that was killed, each holding its
memory and waiting for work forever.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import Any

# How often (s) a worker looks for its parent.
PARENT_CHECK_INTERVAL = 0.5


def exit_with_parent(interval: float = PARENT_CHECK_INTERVAL) -> None:
    """In a worker process: exit at once (os._exit) when the process that started it has gone, checked
    every `interval` seconds by a daemon thread."""
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(interval)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="keytween-parent-watch", daemon=True).start()


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)
    exit_with_parent()


def parallel_map(function: Callable[..., Any], tasks: Iterable[tuple], workers: int) -> Iterator[Any]:
    """function(*task) for each task, yielded in the tasks' order as they finish; in this process when
    workers is 1, else in a pool of that many processes (function must be a module-level function)."""
    tasks = list(tasks)
    if workers <= 1 or len(tasks) <= 1:
        for task in tasks:
            yield function(*task)
        return
    context = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    with ProcessPoolExecutor(min(workers, len(tasks)), mp_context=context, initializer=_one_thread) as pool:
        futures = [pool.submit(function, *task) for task in tasks]
        for future in futures:
            yield future.result()
