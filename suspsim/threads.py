"""How many threads the pair kernels of a run use.

The threaded kernels (the `*_threaded` variants in _kernels/) split their loops into as many
chunks as numba has threads when they are called (fewer for small loops: MIN_CHUNK), and
their results depend on the chunk count (round-off only; see _kernels/neighbours.py): a
run is bit-identical to itself for a given thread count, not across thread counts. So
threads are opt-in: a thread of Python that has not called set_threads runs the serial
kernels, whatever numba's own default (all cores), and a script's numbers do not depend on
the machine it runs on. campaign.py calls set_threads for every run (`suspsim run
--threads N`, default 1).

numba's thread count is per Python thread (numba.set_num_threads), hence so is this
setting: a Dask worker's task threads each set their own.

numba is imported through numba_env.import_numba (a NUMBA_NUM_THREADS it refuses is set
aside there: numba_env.py).
"""

from __future__ import annotations

import threading

from .numba_env import import_numba

_local = threading.local()

# Items (pairs or spheres) per chunk below which a threaded kernel takes fewer chunks: a
# parallel region costs ~10 µs on an idle machine (waking the threads, the barrier), far
# more on a loaded one, and a pair costs ~0.1 µs. A function of the sizes only, so that
# the chunking, hence the numbers, stay fixed for a given thread count.
MIN_CHUNK = 2000

# numba's threading layers, in order of preference, when neither NUMBA_THREADING_LAYER nor
# numba.config chose one. GNU OpenMP first: on 2 threads it gave 1.5x at N = 8000 (1.2x at
# N = 1000; benchmarks/bench_threads.py), where workqueue, numba's own, gave none (the
# process got one core's worth of CPU time on 2 threads). OpenMP does not survive a fork
# of a process that started it: campaign.py never starts it in the process that forks the
# pool. workqueue, always there, is the fall-back where libgomp is missing. TBB, first in
# numba's own order, comes last (never reached): a run on 2 threads took 2x as long as on
# workqueue, and the process spent minutes at exit. workqueue aborts the process when two
# Python threads launch parallel kernels at once (a Dask worker running tasks in several
# threads): call() takes _LAUNCH around them, whatever the layer.
LAYERS = ["omp", "workqueue", "tbb"]  # numba wants all three; workqueue is always there
_LAUNCH = threading.Lock()


def max_threads() -> int:
    """The most threads numba can use in this process (NUMBA_NUM_THREADS, by default the
    number of cores available to the process)."""
    return int(import_numba().config.NUMBA_NUM_THREADS)


def set_threads(n: int) -> None:
    """Run this Python thread's kernels on n numba threads (1: the serial kernels).

    Raises ValueError if n < 1 or n > max_threads() (numba starts its threads once per
    process and cannot add more). For n = 1 numba is left alone unless this thread had
    asked for more before: its threading layer is not started in a process that may fork
    afterwards (GNU OpenMP's does not survive a fork)."""
    if n < 1 or n > max_threads():
        raise ValueError(f"{n} threads: numba can use 1 to {max_threads()} threads in this "
                         "process (NUMBA_NUM_THREADS, by default the number of cores)")
    if n > 1 or getattr(_local, "threads", 1) > 1:
        numba = import_numba()

        if numba.config.THREADING_LAYER == "default":  # nobody chose: see LAYERS
            numba.config.THREADING_LAYER_PRIORITY = LAYERS
        numba.set_num_threads(n)  # starts the layer (once per process)
    _local.threads = n


def kernel_threads() -> int:
    """Chunks, hence threads, of the threaded kernels at this call: 1 (the serial kernels)
    unless this thread asked for more with set_threads, then numba's thread count of the
    calling thread."""
    if getattr(_local, "threads", 1) == 1:
        return 1
    return import_numba().get_num_threads()


def chunks_for(work: int) -> int:
    """Chunks of a threaded kernel over `work` items (pairs or spheres): kernel_threads(),
    fewer when a chunk would get less than MIN_CHUNK items; 1 means the serial kernel."""
    t = kernel_threads()
    return 1 if t == 1 else max(1, min(t, work // MIN_CHUNK))


def call(serial, threaded, *args, work: int):
    """serial(*args) for one chunk, else threaded(*args, chunks) (every `*_threaded` kernel
    takes its chunk count last), chunks = chunks_for(work); threaded kernels one at a time
    per process (_LAUNCH), whichever Python thread calls them."""
    chunks = chunks_for(work)
    if chunks == 1:
        return serial(*args)
    with _LAUNCH:
        return threaded(*args, chunks)
