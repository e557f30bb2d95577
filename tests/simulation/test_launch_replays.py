"""Launches replayed from records on the CPU (warpsph.launches): the same results as plain launches, a new record for
any changed argument, bounded records, and plain taped launches under wp.Tape."""

import pathlib

import numpy as np
import pytest
import warp as wp

import warpsph.launches as replay
from warpsph.cli.arguments import load_scene_module

SCENES = pathlib.Path(__file__).resolve().parents[2] / "scenes"


@wp.kernel
def scaled_plus_offset(values: wp.array(dtype=wp.float32), scale: float, offset: wp.vec3,
                       out: wp.array(dtype=wp.float32)):
    i = wp.tid()
    out[i] = values[i] * scale + offset[0]


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
@pytest.mark.parametrize("dim", [2, 3])
def test_replayed_steps_match_plain_launches_bitwise(solver, dim, monkeypatch):
    """A dam break stepped with replayed launches (the CPU default) ends bitwise where plain wp.launch calls put it,
    and its solver did keep records (CPU only: on CUDA both are plain launches)."""
    dam_break = load_scene_module(SCENES / "dam_break.py")
    spacing = 0.1 / 10 if dim == 2 else 0.1 / 6
    sims = []
    for replaying in (False, True):
        monkeypatch.setattr(replay, "REPLAY_ON_CPU", replaying)
        sim = dam_break.make_scene(dim=dim, spacing=spacing).build(device="cpu", solver=solver)
        sim.advance_to(0.03)
        sims.append(sim)
    plain, replayed = sims
    assert not plain.solver._launches._records
    assert replayed.substeps == plain.substeps
    np.testing.assert_array_equal(replayed.positions(), plain.positions())
    np.testing.assert_array_equal(replayed.velocities(), plain.velocities())
    # every step replays the records the first steps made: none is made per step (an argument rebuilt at every
    # call would make one each time and, past MAX_RECORDS, empty the cache over and over)
    owners = [replayed.solver._launches, replayed.solver._walls._launches]
    counts = [len(owner._records) for owner in owners]
    assert 0 < counts[0] < replay.MAX_RECORDS and counts[1] > 0
    replayed.advance_to(0.05)
    assert [len(owner._records) for owner in owners] == counts


def test_a_record_serves_only_the_arguments_it_was_made_with():
    """Arrays are matched by identity and read at replay; numbers and vectors by value: changing any of them makes
    a new record, and each launch computes what wp.launch would."""
    launches = replay.LaunchReplays("cpu")
    a = wp.array(np.arange(4, dtype=np.float32), device="cpu")
    b = wp.array(np.full(4, 10.0, dtype=np.float32), device="cpu")
    out = wp.zeros(4, dtype=wp.float32, device="cpu")
    cases = [(a, 2.0, wp.vec3(1.0, 0.0, 0.0)), (a, 3.0, wp.vec3(1.0, 0.0, 0.0)), (b, 2.0, wp.vec3(1.0, 0.0, 0.0)),
             (a, 2.0, wp.vec3(-5.0, 0.0, 0.0))]
    for values, scale, offset in cases:
        launches.launch(scaled_plus_offset, 4, [values, scale, offset, out])
        np.testing.assert_array_equal(out.numpy(), values.numpy() * np.float32(scale) + np.float32(offset[0]))
    assert len(launches._records) == len(cases)
    a.fill_(7.0)  # same arguments, new contents: the first record again, reading the array as it is now
    launches.launch(scaled_plus_offset, 4, [a, 2.0, wp.vec3(1.0, 0.0, 0.0), out])
    assert len(launches._records) == len(cases)
    np.testing.assert_array_equal(out.numpy(), np.full(4, 15.0, dtype=np.float32))


def test_records_are_bounded():
    """A caller that keeps passing new arguments does not grow the records past MAX_RECORDS."""
    launches = replay.LaunchReplays("cpu")
    values = wp.ones(2, dtype=wp.float32, device="cpu")
    out = wp.zeros(2, dtype=wp.float32, device="cpu")
    for k in range(replay.MAX_RECORDS + 10):
        launches.launch(scaled_plus_offset, 2, [values, float(k), wp.vec3(0.0), out])
        assert len(launches._records) <= replay.MAX_RECORDS
    np.testing.assert_array_equal(out.numpy(), np.full(2, replay.MAX_RECORDS + 9, dtype=np.float32))


def test_launches_under_a_tape_are_taped_not_replayed(device):
    """Under wp.Tape a launch is a plain taped wp.launch (a replay would leave it off the tape): the gradient
    flows, on every device."""
    launches = replay.LaunchReplays(device)
    values = wp.array(np.arange(3, dtype=np.float32), device=device, requires_grad=True)
    out = wp.zeros(3, dtype=wp.float32, device=device, requires_grad=True)
    launches.launch(scaled_plus_offset, 3, [values, 2.0, wp.vec3(0.0), out])  # a record exists on the CPU
    tape = wp.Tape()
    with tape:
        launches.launch(scaled_plus_offset, 3, [values, 2.0, wp.vec3(0.0), out])
    assert len(tape.launches) == 1
    tape.backward(grads={out: wp.ones(3, dtype=wp.float32, device=device)})
    np.testing.assert_array_equal(values.grad.numpy(), np.full(3, 2.0, dtype=np.float32))


@wp.struct
class Offset:
    value: float


@wp.kernel
def add_struct_offset(values: wp.array(dtype=wp.float32), offset: Offset, scale: wp.mat22,
                      out: wp.array(dtype=wp.float32)):
    i = wp.tid()
    out[i] = values[i] * scale[0, 0] + offset.value


def test_structs_and_matrices_are_keyed_by_value():
    """A wp.struct can change in place, so a record matches it by its packed fields (each call sees its current
    fields: a changed struct gets its own record, the same fields replay the same record); a matrix is matched by
    value like a vector."""
    launches = replay.LaunchReplays("cpu")
    values = wp.ones(2, dtype=wp.float32, device="cpu")
    out = wp.zeros(2, dtype=wp.float32, device="cpu")
    offset = Offset()
    for value, diagonal in ((1.0, 2.0), (5.0, 2.0), (5.0, 3.0), (1.0, 2.0)):
        offset.value = value  # the same struct object, changed in place
        launches.launch(add_struct_offset, 2, [values, offset, wp.mat22(diagonal, 0.0, 0.0, 1.0), out])
        np.testing.assert_array_equal(out.numpy(), np.full(2, diagonal + value, dtype=np.float32))
    assert len(launches._records) == 3  # the last launch replayed the first one's record
    assert replay._argument_key(wp.mat22(1.0, 2.0, 3.0, 4.0)) == replay._argument_key(wp.mat22(1.0, 2.0, 3.0, 4.0))
    assert replay._argument_key(wp.mat22(1.0, 2.0, 3.0, 4.0)) != replay._argument_key(wp.mat22(1.0, 2.0, 3.0, 5.0))


def test_block_size_by_launch_size():
    """Solver CUDA launches of LARGE_LAUNCH_THREADS threads or more take LARGE_LAUNCH_BLOCK_DIM threads per block,
    smaller ones Warp's default; CUDA_BLOCK_DIM overrides both."""
    large = replay.LARGE_LAUNCH_THREADS
    assert replay.cuda_block_dim(large - 1) is None
    assert replay.cuda_block_dim(large) == replay.LARGE_LAUNCH_BLOCK_DIM
    try:
        replay.CUDA_BLOCK_DIM = 64
        assert replay.cuda_block_dim(1) == replay.cuda_block_dim(10 * large) == 64
    finally:
        replay.CUDA_BLOCK_DIM = None


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_results_do_not_depend_on_the_block_size(device, solver, monkeypatch):
    """The dam break stepped with every solver launch in blocks of LARGE_LAUNCH_BLOCK_DIM threads (the threshold
    lowered to 1) ends bitwise where Warp's default block size puts it (on the CPU both are the same launches)."""
    dam_break = load_scene_module(SCENES / "dam_break.py")
    ends = []
    for threshold in (replay.LARGE_LAUNCH_THREADS, 1):
        monkeypatch.setattr(replay, "LARGE_LAUNCH_THREADS", threshold)
        sim = dam_break.make_scene(dim=2, spacing=0.01).build(device=device, solver=solver)
        sim.advance_to(0.03)
        ends.append((sim.positions(), sim.velocities()))
    np.testing.assert_array_equal(ends[0][0], ends[1][0])
    np.testing.assert_array_equal(ends[0][1], ends[1][1])
