"""Kernel launches: replayed records on the CPU, and whether a ``wp.Tape`` is recording.

Replayed launches on the CPU: ``wp.launch`` packs every argument at every call (about 20-30 us a launch on the
CPU, most of a small kernel's cost there); a record (``wp.launch(record_cmd=True)``) keeps the packed arguments and
is launched again without that work.

``LaunchReplays.launch(kernel, dim, inputs)`` stands in for ``wp.launch``. On the CPU it keeps one record per kernel,
dimension and arguments, and replays it: arrays are keyed by identity (a record holds their pointers; the entry keeps
the arrays alive, so no id is reused while it lives), numbers, vectors and matrices by value (a record holds the
values packed at recording), ``wp.struct`` instances by their packed fields (array pointers and shapes, values), so
a struct changed in place matches a record only if the record would launch exactly the same; a launch with any other
kind of argument is not replayed. A replay
therefore runs exactly the launch ``wp.launch`` would. On CUDA, under a ``wp.Tape`` (a replay
is not taped; launches kept off tapes replay there too) it is plain ``wp.launch``: CUDA substeps run as captured
graphs (``Simulation.frame_graphs``), where launch overhead is paid once per capture.

Split launches on the CPU: Warp runs a CPU launch as one loop on the calling thread, and its call into the compiled
kernel releases the GIL. ``launch(..., split=Split(...))`` with ``threads > 1`` cuts the launch's threads into
contiguous ranges [first, first + count), one per host thread of a pool, each a replayed record of its own, and
returns once all have run (the next pass reads this one's outputs). The kernel learns its range's first thread from
the argument ``Split.first`` names (the engine's ``Neighbours.first``, or an int). A CPU atomic is a plain
read-modify-write, so the arrays a split kernel reduces into (``Split.maxima``: atomic maxima; ``Split.sums``: integer
atomic adds) are private to each range but the first, and are folded into the kernel's own arrays after the join:
a maximum and an integer sum do not depend on the order of their terms, so the result has the bits of one thread.
Kernels with float atomic adds (the fluid's scatter onto the walls) are never split. On CUDA, under a recording
``wp.Tape``, inside a CPU graph capture (``wp.ScopedCapture``: a captured graph replays launches, not the folds) and
with ``threads == 1`` a split launch is the plain one.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import warp as wp
from warp._src.codegen import StructInstance


def recording_tape():
    """The ``wp.Tape`` recording launches now, or None. The one place that reads Warp's private runtime for it: Warp
    (1.19-1.20) has no public query for the active tape; ``wp.Tape.__enter__`` sets ``wp._src.context.runtime.tape``.
    If a Warp release moves it, only this function changes."""
    return wp._src.context.runtime.tape


#: records kept per LaunchReplays before it starts afresh. A Simulation's steps need few (measured on the dam
#: breaks: WCSPH 9, DFSPH 24, the wall extrapolation and the neighbour list 3 each, for both States it alternates);
#: the cap bounds what a caller that keeps passing new States costs: each record keeps its arrays alive
MAX_RECORDS = 64

#: threads per block of every solver CUDA launch, overriding the choice by launch size below (None: by size); an
#: A/B knob (tools/ab.py --block-dims), not an option: the solvers' results do not depend on it
CUDA_BLOCK_DIM: int | None = None

#: threads per block of a solver CUDA launch of at least LARGE_LAUNCH_THREADS threads; smaller ones keep Warp's
#: default of 256. Measured on an H100 (docs/performance.md#cuda-block-size): 128 threads took the replayed substep
#: to 0.95x at 1e6 and 0.96x at 1e7 fluid particles, 1.00x at 9k and 1.02x at 97k
LARGE_LAUNCH_BLOCK_DIM = 128
LARGE_LAUNCH_THREADS = 300_000


def cuda_block_dim(threads: int) -> int | None:
    """Threads per block of a solver CUDA launch over ``threads`` threads: ``CUDA_BLOCK_DIM`` where set, else
    ``LARGE_LAUNCH_BLOCK_DIM`` from ``LARGE_LAUNCH_THREADS`` threads on, else None (Warp's default)."""
    if CUDA_BLOCK_DIM:
        return CUDA_BLOCK_DIM
    return LARGE_LAUNCH_BLOCK_DIM if threads >= LARGE_LAUNCH_THREADS else None

#: whether LaunchReplays made from now on replay on the CPU (False: plain wp.launch everywhere, for A/B runs and the
#: tests that compare the two)
REPLAY_ON_CPU = True

#: the fewest threads of a range in a split launch: below it the hand-over costs more than the range's work (about
#: 0.2 us a particle in a 2D pass, 0.7 us in 3D): 2 threads against 1 with ranges of 64, a 2D dam break of 968
#: particles 1.49x slower, 3D of 1000 0.88x (docs/performance.md#cpu-threads)
MIN_SPLIT_THREADS = 1024

#: ranges per host thread in a split launch: the host threads take ranges as they finish the last, so a range of
#: costly particles (near walls, in a splash) delays the pass by a fraction of a thread's share
RANGES_PER_THREAD = 4

_VALUE_TYPES = (int, float, bool)


def split_ranges(threads: int, dim: int) -> int:
    """The ranges a split launch of ``dim`` threads is cut into on ``threads`` host threads (1: not cut)."""
    return min(threads * RANGES_PER_THREAD, int(dim) // MIN_SPLIT_THREADS) if threads > 1 else 1


@dataclass(frozen=True)
class Split:
    """How ``LaunchReplays.launch`` may cut a launch into ranges of threads (module docstring), by the names of the
    kernel's arguments (their positions are read from the kernel's signature, so an argument added before them
    cannot shift them).

    Attributes:
        first: the argument carrying the range's first thread: a ``wp.struct`` with an int field ``first`` (the
            engine's ``Neighbours``: a copy per range) or an int (replaced per range); the kernel's thread
            ``wp.tid()`` works on ``first + wp.tid()``
        maxima: the arrays the kernel ``wp.atomic_max``-es into
        sums: the integer arrays the kernel ``wp.atomic_add``-s into
    """

    first: str
    maxima: tuple[str, ...] = ()
    sums: tuple[str, ...] = ()

    def positions(self, kernel) -> tuple[int, tuple[int, ...], tuple[int, ...]]:
        """(first, maxima, sums) as positions among ``kernel``'s arguments; a ValueError naming a missing one."""
        return _split_positions(self, kernel)


@functools.lru_cache(maxsize=None)
def _split_positions(split: Split, kernel) -> tuple[int, tuple[int, ...], tuple[int, ...]]:
    """``Split.positions``, once per split and kernel (a split launch asks at every launch)."""
    labels = [arg.label for arg in kernel.adj.args]

    def position(name: str) -> int:
        if name not in labels:
            raise ValueError(f"Split: kernel {kernel.key} has no argument {name!r} (its arguments: {labels})")
        return labels.index(name)

    return (position(split.first), tuple(position(n) for n in split.maxima),
            tuple(position(n) for n in split.sums))


_POOLS: dict = {}
_POOLS_LOCK = threading.Lock()


def _pool(workers: int) -> ThreadPoolExecutor:
    """The process's pool of ``workers`` host threads (made once per count; the calling thread runs a range too)."""
    with _POOLS_LOCK:
        pool = _POOLS.get(workers)
        if pool is None:
            pool = _POOLS[workers] = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="warpsph-cpu")
        return pool


def _record_key(kernel, dim: int, inputs: list):
    """The key a launch's record is kept under (plain arrays by id, inline: the key costs about 1 us per argument
    through ``_argument_key``), or None for a launch that is not replayed (``_NotReplayable``)."""
    try:
        return (kernel, dim, *[id(a) if type(a) is wp.array else _argument_key(a) for a in inputs])
    except _NotReplayable:
        return None


class _NotReplayable(Exception):
    """An argument a record could not be matched to safely (a kind this module does not know): such a launch is a
    plain ``wp.launch``."""


def _argument_key(value):
    """What identifies ``value`` in a record: arrays by identity, numbers, Warp scalars, vectors, matrices and
    ``wp.struct`` instances by value. Anything else raises ``_NotReplayable``."""
    kind = type(value)
    if kind in _VALUE_TYPES:
        return value
    if isinstance(value, wp.array):
        return id(value)
    if wp.types.type_is_vector(kind):
        return (kind, tuple(value))
    if wp.types.type_is_matrix(kind):
        return (kind, tuple(tuple(row) for row in value))
    if wp.types.type_is_scalar(kind):
        return (kind, value.value)
    if isinstance(value, StructInstance):  # by its packed fields: a struct changed in place gets a new record
        return (type(value), bytes(value.__ctype__()))
    raise _NotReplayable(kind)


@dataclass
class LaunchRecord:
    """One launch seen by ``recording_launches``: the kernel's key, its threads, the bytes of the arrays it was
    given (``launch_bytes``) and the host time the call took (s; on the CPU, whose launches run to completion, the
    kernel's time; on CUDA only the launch's)."""

    kernel: str
    threads: int
    array_bytes: int
    host_seconds: float


_LAUNCH_LOG: list | None = None


def launch_bytes(inputs) -> int:
    """The bytes of the distinct arrays among ``inputs`` and inside their ``wp.struct`` fields (what a launch could
    stream once: an estimate of its memory traffic that ignores re-reads of gathered neighbours)."""
    seen, total = set(), 0
    stack = list(inputs)
    while stack:
        value = stack.pop()
        if isinstance(value, wp.array):
            if value.ptr is not None and value.ptr not in seen:
                seen.add(value.ptr)
                total += value.capacity
        elif isinstance(value, StructInstance):
            stack.extend(getattr(value, name) for name in type(value)._cls.__annotations__)
    return total


@contextlib.contextmanager
def recording_launches():
    """Logs every launch of every ``LaunchReplays`` made inside the block (``LaunchRecord``s, in order)."""
    global _LAUNCH_LOG
    log, previous = [], _LAUNCH_LOG
    _LAUNCH_LOG = log
    try:
        yield log
    finally:
        _LAUNCH_LOG = previous


class LaunchReplays:
    """Launches of one solver on one device, replayed from records on the CPU (see the module docstring).

    Attributes:
        device: the Warp device launched on
        replaying: True on the CPU (records kept and replayed), False on CUDA (plain ``wp.launch``) or with
            ``REPLAY_ON_CPU`` off when it was made
    """

    def __init__(self, device, threads: int = 1):
        self.device = wp.get_device(device)
        self.replaying = self.device.is_cpu and REPLAY_ON_CPU
        #: host threads a split launch uses (1: none split; always 1 on CUDA and without replays)
        self.threads = max(1, int(threads)) if self.replaying else 1
        # a split kernel keeps one record per range
        self._most_records = MAX_RECORDS * (self.threads * RANGES_PER_THREAD if self.threads > 1 else 1)
        self._records = {}  # key -> (record, the inputs, kept alive so that no id in the key is reused)
        self._firsts = {}  # (struct key, first) -> (the struct's copy with that first, the original)
        self._private = {}  # (id(array), range) -> (range's array, its numpy view, the original); range 0: its own

    def launch(self, kernel, dim: int, inputs: list, taped: bool = True, split: Split | None = None) -> None:
        """``wp.launch(kernel, dim=dim, inputs=inputs, device=self.device, record_tape=taped)``, replayed from a
        record on the CPU, cut into ranges over ``threads`` host threads where ``split`` says how."""
        self.command(kernel, dim, inputs, taped, split)()

    def command(self, kernel, dim: int, inputs: list, taped: bool = True, split: Split | None = None,
                block: bool = False):
        """The launch of ``kernel`` over ``dim`` threads with ``inputs`` as a callable of no arguments, for a loop
        that runs it many times: on the CPU the record's replay, else ``wp.launch``. ``taped``: whether a
        ``wp.Tape`` recording now must record the launch (then it is a plain launch); False for launches kept off
        tapes (``record_tape=False``), which replay under a tape too. ``split``: how the launch may be cut into
        ranges of threads run on ``threads`` host threads at once (module docstring); None: one range. ``block``:
        the launch is one thread block of ``dim`` threads for a kernel of tile operations (``wp.tid()`` gives
        (0, lane)), never split. Inside ``recording_launches`` every call is also logged."""
        ranges = split_ranges(self.threads, dim)
        if block:
            run = self._command(kernel, (1, int(dim)), inputs, taped, block_dim=int(dim))
        elif split is not None and ranges > 1 and not (taped and recording_tape() is not None):
            run = self._split_command(kernel, int(dim), inputs, split, ranges)
        else:
            run = self._command(kernel, dim, inputs, taped)
        log = _LAUNCH_LOG
        if log is None:
            return run

        def logged():
            start = time.perf_counter()
            run()
            log.append(LaunchRecord(kernel.key, int(dim), launch_bytes(inputs), time.perf_counter() - start))

        return logged

    def _command(self, kernel, dim, inputs: list, taped: bool, block_dim: int | None = None):
        """``dim``: threads, or (1, block_dim) for one block of ``block_dim`` threads."""
        blocks = {"block_dim": block_dim} if block_dim else {}
        if not self.replaying or (taped and recording_tape() is not None):
            # dim is a thread count except for a one-block launch, whose block_dim ``blocks`` gives
            block_size = cuda_block_dim(dim) if self.device.is_cuda and not block_dim else None
            extra = {"block_dim": block_size} if block_size else {}
            return functools.partial(wp.launch, kernel, dim=dim, inputs=inputs, device=self.device,
                                     record_tape=taped, **{**extra, **blocks})
        key = _record_key(kernel, dim, inputs)
        if key is None:
            return functools.partial(wp.launch, kernel, dim=dim, inputs=inputs, device=self.device,
                                     record_tape=taped, **blocks)
        entry = self._records.get(key)
        if entry is None:
            self._make_room()
            record = wp.launch(kernel, dim=dim, inputs=inputs, device=self.device, record_cmd=True, **blocks)
            entry = self._records[key] = (record.launch, list(inputs))
        return entry[0]

    def _make_room(self) -> None:
        """Forgets every record (and the split launches' copies) once MAX_RECORDS of them are kept."""
        if len(self._records) >= self._most_records:
            self._records.clear()
            self._firsts.clear()
            self._private.clear()

    def _split_command(self, kernel, dim: int, inputs: list, split: Split, ranges: int):
        """The launch cut into ``ranges`` contiguous ranges of threads (``Split``), run at once by the calling thread
        and ``threads - 1`` pool threads, each taking the next range not yet taken. Each range's record is made here,
        on the calling thread, so Warp loads the module before any range runs. The run is kept with the records,
        under the key of the whole launch: a pass launched again with the same arguments reuses it."""
        key = _record_key(kernel, dim, inputs)
        entry = None if key is None else self._records.get(("split", ranges, key))
        if entry is not None:
            return entry[0]
        run = self._new_split_run(kernel, dim, inputs, split, ranges)
        if key is not None:
            self._make_room()
            self._records[("split", ranges, key)] = (run, list(inputs))
        return run

    def _new_split_run(self, kernel, dim: int, inputs: list, split: Split, ranges: int):
        """The callable of ``_split_command``: the ranges' records, their private reduction arrays and the folds."""
        bounds = [dim * r // ranges for r in range(ranges + 1)]
        first_index, maxima_indices, sums_indices = split.positions(kernel)
        # reduction input -> (the kernel's array, the private arrays of ranges 1, 2, ...), as numpy views
        folds = {index: (self._view(inputs[index]), []) for index in (*maxima_indices, *sums_indices)}
        runs, chunks = [], []
        for r in range(ranges):
            chunk = list(inputs)
            chunks.append(chunk)  # the run below keeps them: a record holds their pointers
            chunk[first_index] = self._first(inputs[first_index], bounds[r])
            if r > 0:
                for index, (_, privates) in folds.items():
                    private, view = self._private_array(inputs[index], r)
                    chunk[index] = private
                    privates.append(view)
            runs.append(self._command(kernel, bounds[r + 1] - bounds[r], chunk, False))
        maxima = [folds[index] for index in maxima_indices]
        sums = [folds[index] for index in sums_indices]
        helpers = min(self.threads, ranges) - 1
        pool = _pool(helpers)
        device = self.device
        # a CPU graph capture (wp.ScopedCapture, Simulation.frame_graphs) records launches, not the folds below:
        # there the launch stays whole
        whole = self._command(kernel, dim, inputs, False)

        def take(queue):
            for r in iter(queue.__next__, None):  # itertools.count's next is atomic under the GIL
                if r >= ranges:
                    return
                runs[r]()

        def run(kept=chunks):
            if device.is_capturing:
                whole()
                return
            for original, privates in maxima:  # each range starts from the value the whole launch starts from
                for private in privates:
                    private[...] = original
            for _, privates in sums:
                for private in privates:
                    private[...] = 0
            queue = itertools.count()
            futures = [pool.submit(take, queue) for _ in range(helpers)]
            try:
                take(queue)
            finally:
                for future in futures:
                    future.result()
            for original, privates in maxima:  # folded in the ranges' order
                for private in privates:
                    np.maximum(original, private, out=original)
            for original, privates in sums:
                for private in privates:
                    original += private  # integer adds: exact (wrapping as the atomics do) in any order

        return run

    def _first(self, carrier, first: int):
        """``carrier`` (a ``wp.struct`` with a field ``first``, or an int) for the range starting at thread
        ``first``: a struct's copy is kept, keyed by the original's packed fields."""
        if not isinstance(carrier, StructInstance):
            if type(carrier) is not int:
                raise TypeError(f"Split.first must name a wp.struct with a field 'first' or an int; got "
                                f"{type(carrier).__name__}")
            return int(carrier) + first
        key = (type(carrier), bytes(carrier.__ctype__()), first)
        entry = self._firsts.get(key)
        if entry is None:
            copy = carrier._cls()
            copy.assign(carrier)
            copy.first = carrier.first + first
            entry = self._firsts[key] = (copy, carrier)
        return entry[0]

    def _private_array(self, array: wp.array, r: int):
        """Range ``r``'s own copy of the reduction array ``array`` (made once) and its numpy view."""
        key = (id(array), r)
        entry = self._private.get(key)
        if entry is None:
            if not isinstance(array, wp.array):
                raise TypeError(f"Split.maxima and Split.sums must name wp.arrays; got {type(array).__name__}")
            private = wp.empty_like(array)
            entry = self._private[key] = (private, private.numpy(), array)
        return entry[0], entry[1]

    def _view(self, array: wp.array):
        """The numpy view of the CPU array ``array`` (kept with the array, so its id is not reused)."""
        key = (id(array), 0)
        entry = self._private.get(key)
        if entry is None:
            entry = self._private[key] = (array, array.numpy(), array)
        return entry[1]
