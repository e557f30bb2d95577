"""Checkpoint and restart: ``Simulation.save(path)`` / ``Simulation.load(path)``.

A checkpoint is one NumPy ``.npz`` file, read with ``allow_pickle=False`` (nothing in it is executed on load):

- ``meta``: a JSON string: ``format`` (``"warpsph-checkpoint"``), ``version`` (:data:`FORMAT_VERSION`), the
  warpsph version that wrote it, the Scene's description (dim, spacing in m, gravity in m/s^2, rest density in
  kg/m^3, kinematic viscosity in m^2/s, tank, fluid blocks with their velocities, obstacles, periodic axes, all in
  SI units), the validated ``Numerics`` in force when saved (a retried frame may have halved the CFL factors), the
  Model's derived scalars (support radius, c0, particle volume, gradient scale: compared after the rebuild), the
  Simulation's frame counter, ``speed_limit`` (m/s), ``min_dt`` (s), ``retry_diverged_frames``, ``cfl_halvings``,
  ``obstacle_penetrations``, the substeps since the last reordering into cell order, ``reorder_every`` and
  ``frame_graphs`` (restored on the same kind of device, CPU or CUDA; both move the reordering points);
- the State arrays in storage order (not id order, so the neighbour grid sees the same order and a resumed run
  is bitwise identical): ``positions`` (N, 3) float32 m, ``velocities`` (N, 3) float32 m/s, ``masses`` (N,)
  float32 kg, ``ids`` (N,) int32, ``densities`` (N,) float32 kg/m^3, ``pressures`` (N,) float32 Pa,
  ``position_carry`` (N, 3) float32 m (the compensated drift's carry; read as zeros from files without it),
  ``density_carry`` (N,) float32 kg/m^3 (the compensated continuity density's; likewise);
- the Clock: ``time`` and ``end_time`` (1,) float64 s, ``dt`` and ``cfl_dt`` (1,) float32 s, ``substeps`` (1,) int32;
- the solver's carried arrays (``solver.carried_arrays()``: WCSPH's clamp counter; DFSPH's also the warm-start
  stiffness totals (N,) float32, the last time step, the iteration counters and residuals; with a Verlet neighbour list
  (``neighbour_skin`` > 0) its skin list (int32), reference positions (N, 3) float32 m and build counter), stored
  as ``solver.<name>``;
- the run-time ``Coefficients``: ``stiffness`` (1,) float32 (k in m^2/s^2 or B in Pa), ``kinematic_viscosity``
  (1,) float32 m^2/s, ``alpha`` (1,) float32, ``gravity`` (1, 3) float32 m/s^2 (they may have been changed after
  build);
- with emitters, sinks or open sides (``warpsph.flow``): ``meta["flow"]`` (the active count, the next id, the layers
  each emitter has emitted, the particles and mass emitted and removed, the dropped layers) and ``flow.removed``
  (N,) float32 (the removal marks since the last batch boundary), ``flow.removed_count`` (1,) int32 and
  ``flow.removed_mass`` (1,) float64 kg; the arrays above then hold the N active particles;
- ``boundary_positions`` (Nb, 3) float32 m: compared with the rebuilt walls, so a file from a warpsph whose wall
  sampling differs is refused rather than silently resumed against other walls (moving solids' at rest: a motion is
  a pure function of the clock's time, which places them again at the next substep).

Everything else a substep reads (neighbour grid, accelerations, max speed/acceleration, wall pressures) is recomputed
from these at the start of the next substep, so nothing more carries over.

Not restored: open USD/VTK writers of an interrupted ``run`` (a resumed ``run`` starts a new cache whose frame 0
is the checkpoint's state, and ``run`` counts its frames from 0 again), the ``on_frame`` callback, user-set
external accelerations (``solver.set_external_accelerations``), a Simulation built without a Scene (it cannot be
saved), and anything the user attached to the objects. Bitwise reproduction holds on the same device and the same
warpsph/Warp versions; on another device the resumed run is the same physics but not the same bits.

Loading checks the file, and returns no Simulation when a check fails: a zip archive of arrays (a .npy, a pickle or
another file under the name is refused), each member's CRC-32 (a changed byte is caught), every metadata field
(present, of its type and range: e.g. ``speed_limit`` in (0, inf], ``min_dt`` >= 0, ``reorder_every`` an integer
>= 0, ``frame_graphs`` a bool) and every restored array (dtype, shape, finite values, positive masses, distinct ids
>= 0). Every failure is a ``CheckpointError`` that names the file and the field or array.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import tempfile
import zipfile
import zlib

import numpy as np
import warp as wp

from ..boundary.moving import rest_boundary_positions
from ..errors import CheckpointError, SceneTooLarge
from ..version import __version__

FORMAT_NAME = "warpsph-checkpoint"
#: bumped whenever the file layout or what a file means changes; a file of another version is refused with a clear
#: error. 4: DFSPH's viscous wall term follows ``wall_velocity`` (it saw walls at rest before), so a version-3 DFSPH
#: file would resume with other physics; version-3 WCSPH files have the same layout and are read (a scene whose walls
#: are now sampled differently, n + 0.5 spacings long, is still refused by the wall comparison on load).
#: 5: the kernel is normalised on the lattice (``SolverConfig.kernel_scale``) and a particle's mass is rho dx^dim;
#: older files hold m = rho V0 with V0 = 1 / sum_lattice W of the continuum-normalised kernel, the same dynamics, and
#: are read with their masses scaled by dx^dim / V0 (``LATTICE_MASS_VERSIONS``; a file with emitters is refused:
#: their nozzles' layers changed with the particle volume).
FORMAT_VERSION = 5
LATTICE_MASS_VERSIONS = (3, 4)
WCSPH_COMPATIBLE_VERSIONS = (3,)

_STATE_FIELDS = {  # name: (numpy dtype, trailing shape)
    "positions": (np.float32, (3,)), "velocities": (np.float32, (3,)), "masses": (np.float32, ()),
    "ids": (np.int32, ()), "densities": (np.float32, ()), "pressures": (np.float32, ()),
}
_CLOCK_FIELDS = {"time": np.float64, "end_time": np.float64, "dt": np.float32, "cfl_dt": np.float32,
                 "substeps": np.int32}
_COEFFICIENT_FIELDS = ("stiffness", "kinematic_viscosity", "alpha", "gravity")
_MODEL_SCALARS = ("support_radius", "speed_of_sound", "particle_volume", "gradient_scale", "rest_density", "spacing")


def save(sim, path) -> pathlib.Path:
    """Writes ``sim``'s checkpoint to ``path`` (a ``.npz`` file; written to a temp file and renamed into place, so an
    interrupted save never leaves a half-written checkpoint). Returns the path."""
    path = pathlib.Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"path must end in .npz (a NumPy archive); got {str(path)!r}")
    if sim.scene is None:
        raise ValueError("save: this Simulation was not built from a Scene, so it cannot be rebuilt; build it with "
                         "Scene.build to checkpoint it")
    if not path.parent.is_dir():
        raise ValueError(f"path: the folder {str(path.parent)!r} does not exist")
    m = sim.model
    meta = {
        "format": FORMAT_NAME, "version": FORMAT_VERSION, "warpsph_version": __version__,
        "device": str(m.device), "scene": sim.scene.to_dict(),
        "numerics": m.numerics.as_keywords(),
        "model": {k: getattr(m, k) for k in _MODEL_SCALARS},
        "frame": int(sim.frame), "speed_limit": float(sim.speed_limit), "min_dt": float(sim.min_dt),
        "retry_diverged_frames": int(sim.retry_diverged_frames), "cfl_halvings": int(sim.cfl_halvings),
        "obstacle_penetrations": int(sim.obstacle_penetrations),
        "substeps_since_reorder": int(sim._substeps_since_reorder), "reorder_every": int(sim.reorder_every),
        "frame_graphs": bool(sim.frame_graphs),
        "particle_count": sim.fluid_count, "boundary_count": m.boundary_count,
    }
    arrays = {"meta": np.array(json.dumps(meta))}
    for name in _STATE_FIELDS:
        arrays[name] = getattr(sim.state, name).numpy()
    arrays["position_carry"] = sim.state.position_carry.numpy()
    arrays["density_carry"] = sim.state.density_carry.numpy()
    for name in _CLOCK_FIELDS:
        arrays[name] = getattr(sim.clock, name).numpy()
    for name, array in sim.solver.carried_arrays().items():
        arrays[f"solver.{name}"] = array.numpy()
    for name in _COEFFICIENT_FIELDS:
        arrays[name] = getattr(m.coefficients, name).numpy()
    arrays["boundary_positions"] = rest_boundary_positions(m)
    if sim.flow is not None:  # emitters, sinks, open sides: the active count, next id, layers emitted, marks
        meta["flow"], flow_arrays = sim.flow.checkpoint_data()
        arrays.update(flow_arrays)
        arrays["meta"] = np.array(json.dumps(meta))

    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=".npz.tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def _read(path: pathlib.Path) -> tuple[dict, dict]:
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist (or is not a file)")
    try:
        with open(path, "rb") as f:
            head = f.read(6)
    except OSError as e:
        raise CheckpointError(f"checkpoint {str(path)!r} cannot be read: {e}") from None
    if head.startswith(b"\x93NUMPY"):  # a single array (.npy) under another name
        raise CheckpointError(f"checkpoint {str(path)!r} is a single NumPy array (.npy format), not a .npz archive: "
                              "not a warpsph checkpoint")
    if not head.startswith(b"PK"):  # np.load would take anything else for a pickle (and refuse it)
        what = ("pickled Python data (refused: a checkpoint is read without executing anything)"
                if head[:1] == b"\x80" else "no .npz (zip) archive")
        raise CheckpointError(f"checkpoint {str(path)!r} is not a readable .npz archive: the file holds {what}")
    try:
        loaded = np.load(path, allow_pickle=False)  # never unpickles: nothing in the file is executed
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise CheckpointError(f"checkpoint {str(path)!r} is not a readable .npz archive (corrupt or truncated?): "
                              f"{e}") from None
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise CheckpointError(f"checkpoint {str(path)!r} is not a .npz archive: not a warpsph checkpoint")
    try:
        with loaded as z:
            arrays = {k: z[k] for k in z.files}
    except ValueError as e:
        if "allow_pickle" in str(e):
            raise CheckpointError(f"checkpoint {str(path)!r} holds an array of pickled Python objects, which is "
                                  "refused (a checkpoint is read without executing anything)") from None
        raise CheckpointError(f"checkpoint {str(path)!r} is not a readable .npz archive: {e}") from None
    except zipfile.BadZipFile as e:  # also a changed byte: every member carries a CRC-32
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupt ({e}): the file was damaged after it was "
                              "written") from None
    except (OSError, EOFError, zlib.error) as e:
        raise CheckpointError(f"checkpoint {str(path)!r} is not a readable .npz archive (corrupt or truncated?): "
                              f"{e}") from None
    if "meta" not in arrays:
        raise CheckpointError(f"checkpoint {str(path)!r} has no 'meta' entry: not a warpsph checkpoint")
    meta_array = arrays.pop("meta")
    if meta_array.dtype.kind != "U" or meta_array.ndim != 0:
        raise CheckpointError(f"checkpoint {str(path)!r}: its 'meta' entry is not a JSON string (dtype "
                              f"{meta_array.dtype}, shape {meta_array.shape}): not a warpsph checkpoint")
    try:
        meta = json.loads(str(meta_array))
    except json.JSONDecodeError as e:
        raise CheckpointError(f"checkpoint {str(path)!r}: its 'meta' entry is not valid JSON: {e}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise CheckpointError(f"checkpoint {str(path)!r} is not a warpsph checkpoint (format "
                              f"{meta.get('format') if isinstance(meta, dict) else None!r})")
    version = meta.get("version")
    numerics = meta.get("numerics") if isinstance(meta.get("numerics"), dict) else {}
    readable = version in (FORMAT_VERSION, *LATTICE_MASS_VERSIONS) and not (
        version in WCSPH_COMPATIBLE_VERSIONS and numerics.get("solver", "wcsph") != "wcsph")
    if not readable:
        why = (" (a DFSPH run of version 3 predates DFSPH's mirrored no-slip walls and would resume with other "
               "physics)" if version in WCSPH_COMPATIBLE_VERSIONS else "")
        raise CheckpointError(f"checkpoint {str(path)!r} has format version {version!r}; this warpsph reads versions "
                              f"{', '.join(map(str, (*LATTICE_MASS_VERSIONS, FORMAT_VERSION)))} (3 for WCSPH only)"
                              f"{why}")
    if version in LATTICE_MASS_VERSIONS and "flow" in meta:
        raise CheckpointError(f"checkpoint {str(path)!r} has format version {version!r} and emitters, sinks or open "
                              f"sides: its emitters' layers were laid out for the particle volume of the "
                              f"continuum-normalised kernel and cannot be resumed by this warpsph (version "
                              f"{FORMAT_VERSION})")
    return meta, arrays


def _checked(arrays: dict, name: str, dtype, shape: tuple, path) -> np.ndarray:
    if name not in arrays:
        raise CheckpointError(f"checkpoint {str(path)!r} lacks the array {name!r} (corrupt or incompatible file)")
    a = arrays[name]
    if a.dtype != np.dtype(dtype) or a.shape != shape:
        raise CheckpointError(f"checkpoint {str(path)!r}: array {name!r} has dtype {a.dtype}, shape {a.shape}; "
                              f"expected {np.dtype(dtype)}, {shape}")
    rule = _ARRAY_RULES.get(name)
    if rule is not None and a.size:
        test, allowed = rule
        bad = ~test(a)
        if bad.any():
            first = int(np.flatnonzero(bad.reshape(-1))[0])
            raise CheckpointError(f"checkpoint {str(path)!r}: array {name!r} must hold {allowed}; entry {first} "
                                  f"(flat index) is {a.reshape(-1)[first]!r}")
    if name == "ids" and np.unique(a).size != a.size:
        raise CheckpointError(f"checkpoint {str(path)!r}: array 'ids' must hold distinct particle ids; some repeat")
    return a


def _finite(a):
    return np.isfinite(a)


#: what the values of a restored array may be (a test per entry, and its words for the message)
_ARRAY_RULES = {
    **{name: (_finite, "finite values") for name in ("positions", "velocities", "densities", "pressures",
                                                    "position_carry", "density_carry", "boundary_positions",
                                                    "stiffness", "kinematic_viscosity", "alpha", "gravity")},
    "masses": (lambda a: np.isfinite(a) & (a > 0), "positive finite masses (kg)"),
    "ids": (lambda a: a >= 0, "particle ids >= 0"),
    "time": (_finite, "a finite time (s)"),
    "end_time": (lambda a: ~np.isnan(a), "a time (s) or inf"),
    "dt": (lambda a: np.isfinite(a) & (a >= 0), "a finite time step >= 0 (s)"),
    "cfl_dt": (lambda a: np.isfinite(a) & (a >= 0), "a finite time step >= 0 (s)"),
    "substeps": (lambda a: a >= 0, "a substep count >= 0"),
}


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


#: the metadata a checkpoint must hold: field -> (test, what it must be); JSON gives ints, floats, bools, strings
_META_FIELDS = {
    "device": (lambda v: isinstance(v, str) and v != "", "a device name (a string)"),
    "scene": (lambda v: isinstance(v, dict), "a scene description (an object)"),
    "numerics": (lambda v: isinstance(v, dict) and isinstance(v.get("solver"), str),
                 "the numerics keywords (an object naming its solver)"),
    "model": (lambda v: isinstance(v, dict) and all(_is_real(v.get(k)) and math.isfinite(v[k])
                                                    for k in _MODEL_SCALARS),
              f"the Model's scalars ({', '.join(_MODEL_SCALARS)}: finite numbers)"),
    "frame": (lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
    "speed_limit": (lambda v: _is_real(v) and v > 0, "a speed in m/s in (0, inf]"),
    "min_dt": (lambda v: _is_real(v) and math.isfinite(v) and v >= 0, "a finite time step in s >= 0"),
    "retry_diverged_frames": (lambda v: _is_int(v) and 0 <= v <= 20, "an integer in [0, 20]"),
    "cfl_halvings": (lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
    "obstacle_penetrations": (lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
    "substeps_since_reorder": (lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
    "reorder_every": (lambda v: _is_int(v) and v >= 0, "an integer >= 0 (substeps; 0: never)"),
    "frame_graphs": (lambda v: isinstance(v, bool), "true or false"),
    "particle_count": (lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
    "boundary_count": (lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
}


def _check_meta(meta: dict, path) -> None:
    """Every metadata field present and of its kind, before anything is rebuilt: a CheckpointError names the
    field."""
    for name, (test, allowed) in _META_FIELDS.items():
        if name not in meta:
            raise CheckpointError(f"checkpoint {str(path)!r}: its metadata lacks the field {name!r} (corrupt or "
                                  "incompatible file)")
        try:
            ok = test(meta[name])
        except TypeError:
            ok = False
        if not ok:
            shown = repr(meta[name])
            raise CheckpointError(f"checkpoint {str(path)!r}: metadata field {name!r} must be {allowed}; got "
                                  f"{shown if len(shown) <= 80 else shown[:77] + '...'}")
    if "warpsph_version" in meta and not isinstance(meta["warpsph_version"], str):
        raise CheckpointError(f"checkpoint {str(path)!r}: metadata field 'warpsph_version' must be a string; got "
                              f"{meta['warpsph_version']!r}")


def _load_flow(sim, meta: dict, arrays: dict, path) -> None:
    """The flow's counters and marks (``ParticleFlow.checkpoint_data``) into ``sim``, whose States then view the saved
    count of slots."""
    flow = meta.get("flow")
    if not isinstance(flow, dict):
        raise CheckpointError(f"checkpoint {str(path)!r}: the scene has emitters, sinks or open sides but the file "
                              f"holds no 'flow' metadata (corrupt or incompatible file)")
    count = flow.get("count")
    if not (_is_int(count) and count == meta["particle_count"]):
        raise CheckpointError(f"checkpoint {str(path)!r}: metadata field 'flow' must hold the particle count "
                              f"{meta['particle_count']}; got {count!r}")
    checked = {"flow.removed": _checked(arrays, "flow.removed", np.float32, (count,), path),
               "flow.removed_count": _checked(arrays, "flow.removed_count", np.int32, (1,), path),
               "flow.removed_mass": _checked(arrays, "flow.removed_mass", np.float64, (1,), path)}
    try:
        sim.flow.load_checkpoint(sim, flow, checked)
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint {str(path)!r}: metadata field 'flow' cannot be restored "
                              f"({type(e).__name__}: {e})") from None


#: (field, value) of the numerics fields added since checkpoints were first written: a file without the field ran
#: with that value
NUMERICS_BEFORE_THEY_EXISTED = (
    ("wall_sums", "scatter"),  # the walls were summed by the scatter on every device
    ("rest_density_tolerance", None),  # DFSPH's density solve had one tolerance, at rest too
    ("rest_max_iterations", 400),  # (unused without a rest tolerance)
    ("gradient_cache", False),  # DFSPH recomputed its gradients: the same values
    ("fast_math", False),  # the CUDA passes had IEEE division and square root
    ("wall_hydrostatic_pressure", False),  # DFSPH's walls had none
    ("free_surface_pressure", False),  # DFSPH's deficient particles could be compressed to rho0
    ("max_particles", None),  # no particle limit (before the size guard)
    ("allow_unstable", True),  # any time-step factor (before the stability bounds)
    ("clamp_policy", "count"),  # clamps counted only (before the clamp policy)
    ("surface_tension_model", "csf"),  # no surface tension (the model is the default's)
    ("cpu_threads", 1),  # every pass on one thread (the same bits as any other count)
    ("chebyshev_spectral_radius", 0.0),  # DFSPH's density solve the plain Jacobi iteration
)


def load(path, device, rebuild):
    """Rebuilds the Simulation saved at ``path`` on ``device`` (a ``wp.Device``) with ``rebuild(scene, solver,
    numerics, device) -> Simulation`` (``scene``: the saved ``SceneDescription.to_dict``, ``numerics``: the saved
    keywords without ``solver``) and restores its state, clock, solver state, coefficients and counters. Raises
    ``CheckpointError`` (a ``ValueError``) for a missing, corrupt or incompatible file. (``Simulation.load`` is the
    public entry; it passes the rebuild.)"""
    path = pathlib.Path(path)
    meta, arrays = _read(path)
    _check_meta(meta, path)
    try:
        numerics = dict(meta["numerics"])
        for name, old in NUMERICS_BEFORE_THEY_EXISTED:  # files written before a field existed ran with ``old``
            meta["numerics"].setdefault(name, old)
            numerics.setdefault(name, old)
        solver = numerics.pop("solver")
        sim = rebuild(meta["scene"], solver, numerics, device)
    except SceneTooLarge as e:  # refused before anything was allocated (warpsph.resources)
        raise CheckpointError(f"checkpoint {str(path)!r}: {e}") from None
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint {str(path)!r}: its scene or numerics cannot be rebuilt by this warpsph "
                              f"({type(e).__name__}: {e})") from None
    m = sim.model
    if m.numerics.as_keywords() != meta["numerics"]:
        raise CheckpointError(f"checkpoint {str(path)!r}: the rebuilt numerics differ from the saved ones")
    legacy_masses = meta["version"] in LATTICE_MASS_VERSIONS
    for k in _MODEL_SCALARS:
        if legacy_masses and k == "particle_volume":  # the file's V0 = 1 / sum_lattice W of the unscaled kernel
            continuum_volume = m.particle_volume * m.config.kernel_scale
            if not math.isclose(meta["model"][k], continuum_volume, rel_tol=1e-9):
                raise CheckpointError(f"checkpoint {str(path)!r}: its particle volume {meta['model'][k]!r} is not "
                                      f"this kernel's lattice volume {continuum_volume!r} (written by warpsph "
                                      f"{meta.get('warpsph_version')}); it cannot be resumed")
            continue
        if getattr(m, k) != meta["model"][k]:
            raise CheckpointError(f"checkpoint {str(path)!r}: the rebuilt Model's {k} = {getattr(m, k)!r} differs "
                                  f"from the saved {meta['model'][k]!r} (written by warpsph "
                                  f"{meta.get('warpsph_version')}); it cannot be resumed exactly")
    if sim.flow is not None:
        _load_flow(sim, meta, arrays, path)
    n, nb = sim.fluid_count, m.boundary_count
    if n != meta["particle_count"] or nb != meta["boundary_count"]:
        raise CheckpointError(f"checkpoint {str(path)!r}: the rebuilt scene has {n} fluid and {nb} wall particles, "
                              f"the file {meta['particle_count']} and {meta['boundary_count']}")
    walls = _checked(arrays, "boundary_positions", np.float32, (nb, 3), path)
    if not np.array_equal(walls, rest_boundary_positions(m)):
        raise CheckpointError(f"checkpoint {str(path)!r}: the rebuilt wall particles differ from the saved ones "
                              f"(written by warpsph {meta.get('warpsph_version')})")
    for name, (dtype, tail) in _STATE_FIELDS.items():
        values = _checked(arrays, name, dtype, (n, *tail), path)
        if name == "masses" and legacy_masses:  # m = rho V0 -> rho dx^dim: the same dynamics (FORMAT_VERSION)
            values = (values.astype(np.float64) * (m.particle_volume / meta["model"]["particle_volume"])).astype(
                np.float32)
        getattr(sim.state, name).assign(values)
    # files written before the compensated drift (warpsph.sph.compensated) hold no carry: their positions are exact
    if "position_carry" in arrays:
        sim.state.position_carry.assign(_checked(arrays, "position_carry", np.float32, (n, 3), path))
    else:
        sim.state.position_carry.zero_()
    # a file without it holds densities as the float32 sum left them (no carry)
    if "density_carry" in arrays:
        sim.state.density_carry.assign(_checked(arrays, "density_carry", np.float32, (n,), path))
    else:
        sim.state.density_carry.zero_()
    for name, dtype in _CLOCK_FIELDS.items():
        getattr(sim.clock, name).assign(_checked(arrays, name, dtype, (1,), path))
    for name, array in sim.solver.carried_arrays().items():
        dtype = np.int32 if array.dtype == wp.int32 else np.float32
        shape = tuple(array.shape) + ((3,) if array.dtype == wp.vec3 else ())
        array.assign(_checked(arrays, f"solver.{name}", dtype, shape, path))
    for name in _COEFFICIENT_FIELDS:
        arr = getattr(m.coefficients, name)
        shape = (1, 3) if name == "gravity" else (1,)
        arr.assign(_checked(arrays, name, np.float32, shape, path))
    sim._next.assign(sim.state)
    sim.frame = int(meta["frame"])
    sim.speed_limit = float(meta["speed_limit"])
    sim.min_dt = float(meta["min_dt"])
    sim.retry_diverged_frames = int(meta["retry_diverged_frames"])
    sim.cfl_halvings = int(meta["cfl_halvings"])
    sim.obstacle_penetrations = int(meta["obstacle_penetrations"])
    # the reordering phase: summation order changes float rounding, so a resumed run reorders when the original did
    sim._substeps_since_reorder = int(meta["substeps_since_reorder"])
    # both move the reordering points (graph replays reorder at batch ends), so they are part of the run
    sim.reorder_every = int(meta["reorder_every"])
    if (meta["device"] == "cpu") == (str(m.device) == "cpu"):  # another kind of device keeps its own default
        sim.frame_graphs = bool(meta["frame_graphs"])
    wp.synchronize_device(m.device)
    return sim
