"""What the ranks of a distributed run send one another: particle records, and the ghost values of one pass.

Local arrays are [owned | ghosts]: slots [0, owned) hold the particles this rank owns, the slots after them copies
of the other ranks' particles within the halo of its slab (``decomposition``). Two kinds of exchange:

* at the start of every substep (``DistributedSimulation``): the owned particles' full records (``MIGRATION_FIELDS``
  and the solver's per-particle arrays) move to the rank whose slab now holds them, and the ``GHOST_FIELDS`` of the
  particles within a halo are copied to the ranks that need them. Records are float32 rows (ids bit-cast, so they
  travel exactly), sent with one ``MPI_Alltoallv``;
* between the passes of a step (``GhostExchange``, the solver's ``exchange`` hook): one or more per-particle arrays'
  values at the owned slots that are ghosts elsewhere, into the ghost slots of the ranks holding them, in the order
  of the substep's ghost lists; the maxima that set the time step, and the DFSPH residual sum.

Device arrays are staged through host memory: on the CPU the host views of the arrays, on CUDA a gather kernel into
a send buffer, a copy to the host, and a copy from a pinned host buffer back into the ghost slots
(docs/distributed.md, "Transport").
"""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from ..sph.time_step import criterion_magnitude
from . import comm as _comm

#: (State attribute, float32 columns) of a migrating particle: everything a step carries besides the solver's arrays
MIGRATION_FIELDS = (("positions", 3), ("velocities", 3), ("masses", 1), ("ids", 1), ("densities", 1),
                    ("pressures", 1), ("position_carry", 3), ("density_carry", 1))
#: what a ghost needs at the start of a substep: what the passes read of a neighbour (the carries are read only by
#: the particle's own drift)
GHOST_FIELDS = (("positions", 3), ("velocities", 3), ("masses", 1), ("ids", 1), ("densities", 1),
                ("pressures", 1))


def columns(fields) -> int:
    """Float32 columns of a record of ``fields`` ((name, width) pairs)."""
    return sum(width for _, width in fields)


def pack(arrays: dict, fields) -> np.ndarray:
    """Records ((n, columns) float32) of host arrays (name -> (n,) or (n, w) numpy); int32 arrays are bit-cast, so
    ids arrive exactly."""
    parts = []
    for name, width in fields:
        a = np.asarray(arrays[name])
        if a.dtype == np.int32:
            a = a.view(np.float32)
        parts.append(np.asarray(a, dtype=np.float32).reshape(len(a), width))
    if not parts:
        return np.zeros((0, 0), np.float32)
    return np.ascontiguousarray(np.concatenate(parts, axis=1))


def unpack(records: np.ndarray, fields, int_fields=("ids",)) -> dict:
    """The host arrays of ``records`` (name -> (n,) or (n, 3)): the inverse of ``pack``."""
    out, c = {}, 0
    for name, width in fields:
        block = records[:, c:c + width]
        c += width
        if name in int_fields:
            out[name] = np.ascontiguousarray(block[:, 0]).view(np.int32)
        elif width == 1:
            out[name] = np.ascontiguousarray(block[:, 0])
        else:
            out[name] = np.ascontiguousarray(block)
    return out


def read(array: wp.array, count: int) -> np.ndarray:
    """A host copy of the first ``count`` entries of a device array ((count,) or (count, 3))."""
    return np.array(array.numpy()[:count]) if array.device.is_cpu else array[:count].numpy()


def write(array: wp.array, values: np.ndarray, offset: int = 0) -> None:
    """``array[offset:offset + len(values)] = values`` (host values into a device array)."""
    n = len(values)
    if n == 0:
        return
    if array.device.is_cpu:
        array.numpy()[offset:offset + n] = values
        return
    host = wp.array(np.ascontiguousarray(values), dtype=array.dtype, device="cpu", pinned=True)
    wp.copy(array, host, dest_offset=offset, count=n)


@wp.kernel
def _gather(source: wp.array(dtype=Any), index: wp.array(dtype=wp.int32), out: wp.array(dtype=Any)):
    """out[k] = source[index[k]] (float32 or vec3 per-particle values)."""
    k = wp.tid()
    out[k] = source[index[k]]


@wp.kernel
def _owned_maxima(velocities: wp.array(dtype=wp.vec3), accelerations: wp.array(dtype=wp.vec3),
                  max_speed: wp.array(dtype=wp.float32), max_acceleration: wp.array(dtype=wp.float32)):
    """max |v_i| (m/s) and max |a_i| (m/s^2) over the owned slots, as the solvers' passes take them."""
    i = wp.tid()
    wp.atomic_max(max_speed, 0, criterion_magnitude(wp.length(velocities[i])))
    wp.atomic_max(max_acceleration, 0, criterion_magnitude(wp.length(accelerations[i])))


class GhostExchange:
    """The solver hook of a distributed run (``Solver.exchange``) for one substep's ghost lists.

    Attributes:
        owned_count: the particles this rank owns (local slots [0, owned_count)): the passes whose results the
            neighbours read run over these
        global_count: the fluid particles of every rank (DFSPH's mean residual)
        send_index: wp.array(int32, (S,)): the owned slots sent, grouped by destination rank in rank order
        send_counts, received_counts: (ranks,) int64: slots sent to / ghosts received from each rank
        bytes_sent: bytes this rank has sent in pass exchanges, reductions and substep records since the start
    """

    def __init__(self, comm, device):
        self.comm = comm
        self.device = device
        self.ranks = comm.Get_size()
        self.owned_count = 0
        self.global_count = 0
        self.send_index = wp.zeros(0, dtype=wp.int32, device=device)
        self.send_counts = np.zeros(self.ranks, dtype=np.int64)
        self.received_counts = np.zeros(self.ranks, dtype=np.int64)
        self.bytes_sent = 0
        self._buffers = {}  # dtype -> gather buffer on the device, grown to the largest send list seen

    def set_lists(self, owned_count: int, global_count: int, send_slots: np.ndarray, send_counts, received_counts):
        """The substep's lists: ``send_slots`` ((S,) owned slots, grouped by destination), counts per rank."""
        self.owned_count = int(owned_count)
        self.global_count = int(global_count)
        self.send_index = wp.array(np.asarray(send_slots, dtype=np.int32), dtype=wp.int32, device=self.device)
        self.send_counts = np.asarray(send_counts, dtype=np.int64)
        self.received_counts = np.asarray(received_counts, dtype=np.int64)

    def _gathered(self, array: wp.array) -> np.ndarray:
        """The values of ``array`` at the send slots, on the host ((S,) or (S, 3)): gathered on the device into a
        buffer kept per dtype (the send lists change size every substep), then copied out."""
        size = self.send_index.shape[0]
        buffer = self._buffers.get(array.dtype)
        if buffer is None or buffer.shape[0] < size:
            buffer = self._buffers[array.dtype] = wp.empty(max(size, 1), dtype=array.dtype, device=self.device)
        wp.launch(_gather, dim=size, device=self.device, inputs=[array, self.send_index, buffer])
        return np.array(buffer[:size].numpy())  # a copy: the next array of this dtype reuses the buffer

    def ghosts(self, *arrays) -> None:
        """Each array's (float32 or vec3, local slots) ghost slots [owned_count, owned_count + ghosts) get the values
        their owners hold now (one Alltoallv for all of them)."""
        fields = tuple((f"a{k}", 3 if a.dtype == wp.vec3 else 1) for k, a in enumerate(arrays))
        rows = pack({f"a{k}": self._gathered(a) for k, a in enumerate(arrays)}, fields)
        received, _ = _comm.alltoallv_rows(self.comm, rows, self.send_counts, self.received_counts)
        self.bytes_sent += rows.nbytes
        values = unpack(received, fields, int_fields=())
        for k, a in enumerate(arrays):
            write(a, values[f"a{k}"], self.owned_count)

    def maxima(self, max_speed: wp.array, max_acceleration: wp.array, velocities: wp.array,
               accelerations: wp.array) -> None:
        """The time step's maxima ((1,) float32, m/s and m/s^2) over the owned particles of every rank: the pass
        that wrote them ran over the ghosts too, whose accelerations near the halo's outer edge miss neighbours.
        Recomputed here over the owned slots as the passes compute them (``criterion_magnitude``), then reduced."""
        max_speed.zero_()
        max_acceleration.zero_()
        wp.launch(_owned_maxima, dim=self.owned_count, device=self.device,
                  inputs=[velocities, accelerations, max_speed, max_acceleration])
        local = np.array([max_speed.numpy()[0], max_acceleration.numpy()[0]], dtype=np.float32)
        total = _comm.allreduce_max(self.comm, local)
        self.bytes_sent += local.nbytes
        max_speed.fill_(float(total[0]))
        max_acceleration.fill_(float(total[1]))

    def float_maxima(self, values: wp.array) -> None:
        """The float32 ``values`` ((K,)) become their elementwise maxima over the ranks (exact in any order)."""
        local = values.numpy().astype(np.float32)
        write(values, _comm.allreduce_max(self.comm, local))
        self.bytes_sent += local.nbytes

    def residual(self, parts: wp.array) -> None:
        """The int64 partial sums ``parts`` become their sums over the ranks (exact: integer adds)."""
        local = parts.numpy().astype(np.int64)
        write(parts, _comm.allreduce_sum(self.comm, local))
        self.bytes_sent += local.nbytes
