"""Moving solids on the device: their wall particles placed, turned, and given velocities and accelerations from the
device clock at the start of every step (the motions of ``warpsph.motion``).

Each solid (the tank, each obstacle) is one rigid body of wall particles. For a solid with a motion, its particles'
rest positions x0 and rest normals n0 (in the model's wall order) are kept, and every step:

1. ``evaluate_poses`` (one thread per moving solid) composes the solid's elementary motions at the clock's time t
   (float64, so that sin(2 pi f t) keeps its phase over long runs) into a ``RigidPose`` (rotation q, translation d,
   and their derivatives; the formulas are ``warpsph.motion.Pose.then``'s);
2. ``move_walls`` (one thread per moving wall particle) writes x = R x0 + d, n = R n0, v = d' + omega x r and
   a = d'' + alpha x r + omega x (omega x r) with r = R x0, into the model's wall arrays, and the walls' hash grid is
   rebuilt (the neighbour lists rescan it: ``NeighbourList.refresh_walls``).

A scene without a moving solid has no ``MovingWalls`` (``Model.moving`` is None): none of this module's kernels is
compiled or launched. The wall velocity and acceleration enter the solvers' fluid-wall pairs (WCSPH and DFSPH: the
no-slip velocity and the pressure of Adami et al. 2012 in ``warpsph.boundary.extrapolation``, the terms seeing the
fluid's velocity relative to the wall particle, the continuity and divergence rates).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from ..launches import LaunchReplays
from ..motion import Keyframes, Motion, Oscillation, Rotation
from ..neighbours.grid import CapturableGrid
from ..terms.context import PairContext

#: element kinds on the device
OSCILLATION, ROTATION, KEYFRAMES = 0, 1, 2

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class SolidInfo:
    """One solid of a model: a rigid set of wall particles.

    Attributes:
        name: "tank", or "obstacle_<k>" for the k-th obstacle of the scene
        kind: "tank", "box" or "mesh"
        index: the obstacle's index in the scene's obstacles (-1 for the tank)
        motion: its ``warpsph.motion.Motion``, or None (static)
        center: (3,) m, its rest centre (a box's centre; otherwise the mean of its wall particles): the default
            point torques are taken about (moving with the solid)
        lower, upper: (3,) m, its rest box (a box's, or the bounds of its wall particles)
    """

    name: str
    kind: str
    index: int
    motion: Motion | None
    center: tuple
    lower: tuple = (0.0, 0.0, 0.0)
    upper: tuple = (0.0, 0.0, 0.0)


@wp.struct
class MotionElement:
    """One elementary motion of ``warpsph.motion`` on the device (the fields its kind uses).

    Attributes:
        kind: OSCILLATION, ROTATION or KEYFRAMES
        axis: unit axis (oscillation, rotation)
        center: m, the rotation's centre, or the keyframes' pivot
        amplitude: m (oscillation)
        rate: rad/s, 2 pi f (oscillation) or Omega (rotation)
        phase: rad (oscillation)
        duration: s, when an oscillation stops; < 0: never
        first_key, key_count: the keyframes' rows of the key tables
    """

    kind: int
    axis: wp.vec3
    center: wp.vec3
    amplitude: float
    rate: wp.float64
    phase: wp.float64
    duration: wp.float64
    first_key: int
    key_count: int


@wp.struct
class RigidPose:
    """x = R x0 + d and its derivatives (world frame): ``warpsph.motion.Pose`` on the device.

    Attributes:
        rotation: R as a unit quaternion
        translation: d, m
        angular_velocity: omega, rad/s
        angular_acceleration: alpha, rad/s^2
        velocity: d', m/s
        acceleration: d'', m/s^2
    """

    rotation: wp.quat
    translation: wp.vec3
    angular_velocity: wp.vec3
    angular_acceleration: wp.vec3
    velocity: wp.vec3
    acceleration: wp.vec3


@wp.struct
class MotionTable:
    """Every moving solid's motion, as one kernel argument.

    Attributes:
        elements: wp.array(MotionElement, (E,)): the elementary motions, each solid's in the order they apply
        solid_first, solid_count: wp.array(int32, (S,)): solid s's elements are elements[first : first + count]
        key_times: wp.array(float64, (K,)), s
        key_translations: wp.array(vec3, (K,)), m
        key_rotations: wp.array(quat, (K,))
        key_rates: wp.array(vec3, (K,)), m/s: the translation rate of the segment from key k (0 for a last key)
        key_omegas: wp.array(vec3, (K,)), rad/s: the angular velocity of that segment
    """

    elements: wp.array(dtype=MotionElement)
    solid_first: wp.array(dtype=wp.int32)
    solid_count: wp.array(dtype=wp.int32)
    key_times: wp.array(dtype=wp.float64)
    key_translations: wp.array(dtype=wp.vec3)
    key_rotations: wp.array(dtype=wp.quat)
    key_rates: wp.array(dtype=wp.vec3)
    key_omegas: wp.array(dtype=wp.vec3)


@wp.struct
class MovingWallPairContext:
    """A pass's ``PairContext`` with the wall particles' own velocities, for its moving fluid-wall pairs."""

    pairs: PairContext
    wall_velocities: wp.array(dtype=wp.vec3)  # m/s, (Nb,): ``MovingWalls.velocities``


@wp.func
def pivoted_pose(q: wp.quat, c: wp.vec3, t: wp.vec3, omega: wp.vec3, alpha: wp.vec3, t_rate: wp.vec3,
                 t_accel: wp.vec3) -> RigidPose:
    """x = c + R (x0 - c) + T as x = R x0 + d: d = c + T - R c, d' = T' - omega x R c, d'' = T'' - alpha x R c -
    omega x (omega x R c)."""
    rc = wp.quat_rotate(q, c)
    p = RigidPose()
    p.rotation = q
    p.translation = c + t - rc
    p.angular_velocity = omega
    p.angular_acceleration = alpha
    p.velocity = t_rate - wp.cross(omega, rc)
    p.acceleration = t_accel - wp.cross(alpha, rc) - wp.cross(omega, wp.cross(omega, rc))
    return p


@wp.func
def compose_poses(inner: RigidPose, outer: RigidPose) -> RigidPose:
    """``inner`` then ``outer`` (``warpsph.motion.Pose.then``)."""
    q2 = outer.rotation
    rd1 = wp.quat_rotate(q2, inner.translation)
    rv1 = wp.quat_rotate(q2, inner.velocity)
    rw1 = wp.quat_rotate(q2, inner.angular_velocity)
    w2 = outer.angular_velocity
    a2 = outer.angular_acceleration
    p = RigidPose()
    p.rotation = wp.normalize(q2 * inner.rotation)
    p.translation = rd1 + outer.translation
    p.angular_velocity = w2 + rw1
    p.angular_acceleration = a2 + wp.cross(w2, rw1) + wp.quat_rotate(q2, inner.angular_acceleration)
    p.velocity = wp.cross(w2, rd1) + rv1 + outer.velocity
    p.acceleration = (wp.cross(a2, rd1) + wp.cross(w2, wp.cross(w2, rd1)) + 2.0 * wp.cross(w2, rv1)
                      + wp.quat_rotate(q2, inner.acceleration) + outer.acceleration)
    return p


@wp.func
def identity_pose() -> RigidPose:
    z = wp.vec3(0.0)
    return pivoted_pose(wp.quat_identity(), z, z, z, z, z, z)


@wp.func
def keyframes_pose(table: MotionTable, e: MotionElement, t: wp.float64) -> RigidPose:
    """The keyed pose at t: held before the first and from the last key on, else linear / slerp in its segment
    [t_k, t_k+1) (the velocities of the segment that starts at a key apply at the key)."""
    first = e.first_key
    last = first + e.key_count - 1
    z = wp.vec3(0.0)
    if e.key_count == 1 or t < table.key_times[first]:
        return pivoted_pose(table.key_rotations[first], e.center, table.key_translations[first], z, z, z, z)
    if t >= table.key_times[last]:
        return pivoted_pose(table.key_rotations[last], e.center, table.key_translations[last], z, z, z, z)
    lo = first
    hi = last  # key_times[lo] <= t < key_times[hi]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if table.key_times[mid] <= t:
            lo = mid
        else:
            hi = mid
    t0 = table.key_times[lo]
    s = float((t - t0) / (table.key_times[hi] - t0))
    q = wp.quat_slerp(table.key_rotations[lo], table.key_rotations[hi], s)
    trans = table.key_translations[lo] + s * (table.key_translations[hi] - table.key_translations[lo])
    return pivoted_pose(q, e.center, trans, table.key_omegas[lo], z, table.key_rates[lo], z)


@wp.func
def element_pose(table: MotionTable, e: MotionElement, t: wp.float64) -> RigidPose:
    """The pose of one elementary motion at time t (s)."""
    z = wp.vec3(0.0)
    if e.kind == OSCILLATION:
        held = e.duration >= wp.float64(0.0) and t > e.duration
        te = t
        if held:
            te = e.duration
        theta = e.rate * te + e.phase  # rad, float64: the phase of a long run stays exact
        s = float(wp.sin(theta))
        c = float(wp.cos(theta))
        w = float(e.rate)
        velocity = z
        acceleration = z
        if not held:
            velocity = (e.amplitude * w * c) * e.axis
            acceleration = (-e.amplitude * w * w * s) * e.axis
        return pivoted_pose(wp.quat_identity(), z, (e.amplitude * s) * e.axis, z, z, velocity, acceleration)
    if e.kind == ROTATION:
        angle = e.rate * t
        turns = wp.floor(angle / wp.float64(TWO_PI))
        q = wp.quat_from_axis_angle(e.axis, float(angle - turns * wp.float64(TWO_PI)))
        return pivoted_pose(q, e.center, z, float(e.rate) * e.axis, z, z, z)
    return keyframes_pose(table, e, t)


@wp.kernel(enable_backward=False)
def evaluate_poses(table: MotionTable, time: wp.array(dtype=wp.float64), poses: wp.array(dtype=RigidPose)):
    """poses[s] = the pose of moving solid s at time[0] (s): its elements composed in order."""
    s = wp.tid()
    t = time[0]
    pose = identity_pose()
    first = table.solid_first[s]
    for e in range(first, first + table.solid_count[s]):
        pose = compose_poses(pose, element_pose(table, table.elements[e], t))
    poses[s] = pose


@wp.kernel(enable_backward=False)
def move_walls(
    poses: wp.array(dtype=RigidPose),  # (S,), the moving solids' poses
    indices: wp.array(dtype=wp.int32),  # (Nm,): the moving wall particles' rows k of the wall arrays
    slots: wp.array(dtype=wp.int32),  # (Nm,): each one's solid s
    rest_positions: wp.array(dtype=wp.vec3),  # (Nm,), m, x0
    rest_normals: wp.array(dtype=wp.vec3),  # (Nm,), n0
    positions: wp.array(dtype=wp.vec3),  # out, (Nb,), m: rows k
    normals: wp.array(dtype=wp.vec3),  # out, (Nb,): rows k
    velocities: wp.array(dtype=wp.vec3),  # out, (Nb,), m/s: rows k
    accelerations: wp.array(dtype=wp.vec3),  # out, (Nb,), m/s^2: rows k
):
    j = wp.tid()
    k = indices[j]
    p = poses[slots[j]]
    r = wp.quat_rotate(p.rotation, rest_positions[j])
    w = p.angular_velocity
    positions[k] = r + p.translation
    normals[k] = wp.quat_rotate(p.rotation, rest_normals[j])
    velocities[k] = p.velocity + wp.cross(w, r)
    accelerations[k] = p.acceleration + wp.cross(p.angular_acceleration, r) + wp.cross(w, wp.cross(w, r))


@wp.kernel(enable_backward=False)
def count_inside_moving_boxes(
    positions: wp.array(dtype=wp.vec3),  # (N,), m, fluid
    poses: wp.array(dtype=RigidPose),  # (S,)
    slots: wp.array(dtype=wp.int32),  # (B,): each moving box's solid
    lowers: wp.array(dtype=wp.vec3),  # (B,), m, rest box
    uppers: wp.array(dtype=wp.vec3),  # (B,), m
    dim: int,
    count: wp.array(dtype=wp.int32),  # (1,), atomic: fluid particles inside some box
):
    """Counts the fluid particles strictly inside a moving box, tested in the box's rest frame x0 = R^T (x - d)."""
    i = wp.tid()
    x = positions[i]
    for b in range(slots.shape[0]):
        p = poses[slots[b]]
        x0 = wp.quat_rotate_inv(p.rotation, x - p.translation)
        lo = lowers[b]
        hi = uppers[b]
        inside = int(1)
        for a in range(dim):
            if x0[a] <= lo[a] or x0[a] >= hi[a]:
                inside = 0
        if inside != 0:
            wp.atomic_add(count, 0, 1)
            return


@wp.kernel(enable_backward=False)
def wall_speeds(indices: wp.array(dtype=wp.int32), velocities: wp.array(dtype=wp.vec3),
                max_speed: wp.array(dtype=wp.float32)):
    """max_speed[0] = max(max_speed[0], |v_k|) over the moving wall particles (m/s): the CFL step holds a moving
    wall's displacement per step to the fluid's."""
    wp.atomic_max(max_speed, 0, wp.length(velocities[indices[wp.tid()]]))


@wp.kernel(enable_backward=False)
def advance_time(time: wp.array(dtype=wp.float64), dt: wp.array(dtype=wp.float32)):
    """time[0] += dt[0] (s): a solver stepped without a clock keeps its motions' time so."""
    time[0] = time[0] + wp.float64(dt[0])


def _element(e: Motion, first_key: int) -> MotionElement:
    s = MotionElement()
    s.axis = wp.vec3(0.0, 0.0, 1.0)
    s.center = wp.vec3(0.0)
    s.amplitude = 0.0
    s.rate = wp.float64(0.0)
    s.phase = wp.float64(0.0)
    s.duration = wp.float64(-1.0)
    s.first_key = first_key
    s.key_count = 0
    if isinstance(e, Oscillation):
        s.kind = OSCILLATION
        s.axis = wp.vec3(*e.axis)
        s.amplitude = float(e.amplitude)
        s.rate = wp.float64(e.angular_frequency)
        s.phase = wp.float64(e.phase)
        s.duration = wp.float64(-1.0 if e.duration is None else e.duration)
    elif isinstance(e, Rotation):
        s.kind = ROTATION
        s.axis = wp.vec3(*e.axis)
        s.center = wp.vec3(*e.center)
        s.rate = wp.float64(e.angular_velocity)
    elif isinstance(e, Keyframes):
        s.kind = KEYFRAMES
        s.center = wp.vec3(*e.center)
        s.key_count = e.key_count
    else:
        raise ValueError(f"motion element {e!r} has no device form")
    return s


def motion_table(motions, device) -> MotionTable:
    """The ``MotionTable`` of ``motions`` (one ``warpsph.motion.Motion`` per moving solid) on ``device``."""
    elements, first, count = [], [], []
    times, translations, rotations, rates, omegas = [], [], [], [], []
    for motion in motions:
        first.append(len(elements))
        parts = motion.elements()
        count.append(len(parts))
        for e in parts:
            elements.append(_element(e, len(times)))
            if isinstance(e, Keyframes):
                r, w = e.segment_rates()
                times.extend(e.times.tolist())
                translations.extend(e.translations.tolist())
                rotations.extend(e.rotations.tolist())
                rates.extend(r.tolist())
                omegas.extend(w.tolist())
    table = MotionTable()
    table.elements = wp.array(elements, dtype=MotionElement, device=device)
    table.solid_first = wp.array(first, dtype=wp.int32, device=device)
    table.solid_count = wp.array(count, dtype=wp.int32, device=device)
    table.key_times = wp.array(np.array(times, np.float64), dtype=wp.float64, device=device)
    table.key_translations = wp.array(np.array(translations, np.float32).reshape(-1, 3), dtype=wp.vec3, device=device)
    table.key_rotations = wp.array(np.array(rotations, np.float32).reshape(-1, 4), dtype=wp.quat, device=device)
    table.key_rates = wp.array(np.array(rates, np.float32).reshape(-1, 3), dtype=wp.vec3, device=device)
    table.key_omegas = wp.array(np.array(omegas, np.float32).reshape(-1, 3), dtype=wp.vec3, device=device)
    return table


class MovingWalls:
    """The moving solids of a model and their wall particles (see the module docstring).

    Attributes:
        solids: the model's ``SolidInfo``s that move, in the order of ``slots``' values
        solid_slots: dict solid index (in ``Model.solids``) -> its slot s here
        indices: wp.array(int32, (Nm,)): the moving wall particles' rows of the model's wall arrays
        slots: wp.array(int32, (Nm,)): each one's slot s
        rest_positions, rest_normals: wp.array(vec3, (Nm,)): their x0 (m) and n0
        velocities, accelerations: wp.array(vec3, (Nb,)), m/s and m/s^2: every wall particle's own velocity and
            acceleration (zero for the static ones), written by ``update``
        static: (Nb,) bool numpy array: the wall particles that do not move
        table: the ``MotionTable``
        poses: wp.array(RigidPose, (S,)): the poses of the last ``update`` or ``evaluate``
    """

    def __init__(self, model, solids, boundary_solids: np.ndarray, rest_positions: np.ndarray,
                 rest_normals: np.ndarray):
        device = model.device
        self.model = model
        self.solid_slots = {i: s for s, i in enumerate(i for i, info in enumerate(solids) if info.motion is not None)}
        self.solids = tuple(solids[i] for i in self.solid_slots)
        slot_of = np.full(len(solids), -1, np.int32)
        for i, s in self.solid_slots.items():
            slot_of[i] = s
        per_particle = slot_of[np.asarray(boundary_solids, np.int64)] if len(boundary_solids) else np.zeros(0, int)
        moving = per_particle >= 0
        self.static = ~moving
        rows = np.nonzero(moving)[0]
        self.indices = wp.array(rows.astype(np.int32), dtype=wp.int32, device=device)
        self.slots = wp.array(per_particle[rows].astype(np.int32), dtype=wp.int32, device=device)
        self.rest_positions = wp.array(np.asarray(rest_positions, np.float32)[rows], dtype=wp.vec3, device=device)
        self.rest_normals = wp.array(np.asarray(rest_normals, np.float32)[rows], dtype=wp.vec3, device=device)
        nb = model.boundary_count
        self.velocities = wp.zeros(nb, dtype=wp.vec3, device=device)
        self.accelerations = wp.zeros(nb, dtype=wp.vec3, device=device)
        self.table = motion_table([info.motion for info in self.solids], device)
        self.poses = wp.zeros(len(self.solids), dtype=RigidPose, device=device)
        self._launches = LaunchReplays(device)
        # the walls' grid is rebuilt at every update, inside captured CUDA graphs too (warpsph.neighbours.grid)
        self._grid_builds = CapturableGrid(model.boundary_grid)
        self._grid_builds.save()  # the model built it

    @property
    def particle_count(self) -> int:
        """Nm, the moving wall particles."""
        return self.indices.shape[0]

    def evaluate(self, time: wp.array) -> None:
        """``poses`` at ``time`` (wp.array(float64, (1,)), s) only (the walls stay where they are)."""
        self._launches.launch(evaluate_poses, len(self.solids), [self.table, time, self.poses], taped=False)

    def update(self, time: wp.array) -> None:
        """The moving walls at ``time`` (wp.array(float64, (1,)), s, read on the device): positions, normals,
        velocities and accelerations written into the model's arrays, and the walls' hash grid rebuilt."""
        m = self.model
        self.evaluate(time)
        self._launches.launch(move_walls, self.particle_count,
                              [self.poses, self.indices, self.slots, self.rest_positions, self.rest_normals,
                               m.boundary_positions, m.boundary_normals, self.velocities, self.accelerations],
                              taped=False)
        self._grid_builds.build(m.boundary_positions, m.support_radius)

    def add_speeds(self, max_speed: wp.array) -> None:
        """The moving wall particles' speeds (of the last ``update``) into the time step's atomic max ``max_speed``
        (wp.array(float32, (1,)), m/s)."""
        self._launches.launch(wall_speeds, self.particle_count, [self.indices, self.velocities, max_speed],
                              taped=False)


def rest_boundary_positions(model) -> np.ndarray:
    """(Nb, 3) float32 m: the model's wall particles with its moving solids at rest (their x0): what the model's
    build sampled, whatever time the solids have moved to."""
    positions = model.boundary_positions.numpy()
    moving = model.moving
    if moving is not None:
        positions[moving.indices.numpy()] = moving.rest_positions.numpy()
    return positions
