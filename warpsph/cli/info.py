"""``warpsph info``: versions of warpsph and its dependencies, and the Warp devices of this machine."""

from __future__ import annotations

import platform
import sys

from ..version import __version__


def _version(dist: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None

def _gib(n) -> str:
    return f"{n / 2 ** 30:.1f} GiB"

def cmd_info(args) -> int:
    import numpy as np
    import warp as wp

    lines = [f"warpsph  {__version__}",
             f"python   {platform.python_version()} ({sys.executable})",
             f"warp     {wp.__version__}",
             f"numpy    {np.__version__}"]
    try:
        from pxr import Usd  # lazy: only needed for USD output

        v = ".".join(str(x) for x in Usd.GetVersion())
        dist = _version("usd-core")
        lines.append(f"usd-core {dist if dist else v} (pxr {v})")
    except ImportError:
        lines.append("usd-core not installed")
    wp.init()
    lines.append("devices:")
    for d in wp.get_devices():
        desc = f"  {d.alias:<8}"
        if d.is_cuda:
            extra = [str(getattr(d, "name", ""))]
            total = getattr(d, "total_memory", None)
            if total:
                extra.append(f"{_gib(total)} total")
            free = getattr(d, "free_memory", None)
            if free:
                extra.append(f"{_gib(free)} free")
            arch = getattr(d, "arch", None)
            if arch:
                extra.append(f"sm_{arch}")
            desc += " " + ", ".join(e for e in extra if e)
        else:
            desc += f" {getattr(d, 'name', 'CPU')}"
        lines.append(desc)
    if wp.get_cuda_device_count() == 0:
        lines.append("  (no CUDA device: simulations run on the CPU)")
    lines += _mpi_lines(wp)
    print("\n".join(lines))
    return 0


def _mpi_lines(wp) -> list:
    """mpi4py's version and, under an MPI launcher, this rank, the world's size and the device ``--device cuda``
    gives this rank (docs/distributed.md). mpi4py is imported only under a launcher."""
    from ..distributed import comm

    dist = _version("mpi4py")
    lines = [f"mpi4py   {dist}" if dist else "mpi4py   not installed (pip install warpsph[mpi] for distributed runs)"]
    if not comm.launched_by_mpi() or not dist:
        return lines
    world = comm.world()
    rank, size = world.Get_rank(), world.Get_size()
    gpus = wp.get_cuda_device_count()
    device = f"cuda:{comm.local_rank(world) % gpus}" if gpus else "cpu"
    lines.append(f"mpi      rank {rank} of {size} (rank {comm.local_rank(world)} on this node), --device cuda -> "
                 f"{device}; {comm.mpi().Get_library_version().splitlines()[0].strip()}")
    return lines
