"""Surface tension of a free surface: the continuum surface force (CSF) of the fluid side alone (WCSPH).

Brackbill, Kothe & Zemach 1992 (J. Comput. Phys. 100, 335-354) write the surface tension as a force per volume
f = sigma kappa n delta_s at the interface (n the unit normal into the fluid, kappa the curvature, delta_s the surface
delta), spread over the kernel's width by the gradient of a colour field c (1 in the fluid, 0 outside):
f = sigma kappa grad c. Morris 2000 (Int. J. Numer. Meth. Fluids 33, 333-353) brings this to SPH with the curvature
from the divergence of the normalised colour gradient, taken only where the normal is reliable; Adami, Hu & Adams
2010 (J. Comput. Phys. 229, 5011-5021) compute that divergence with a reproducing approximation, exact for a linear
field. Here only the fluid is simulated, so every sum sees the fluid side of the interface alone; three pre-passes
take care of that free-surface deficit (docs/physics.md#surface-tension derives them). Volumes are rest volumes,
V_j = m_j / rho0: a summation density is deficient at a free surface, which would overstate the volume of exactly the
particles that make the surface.

1. colour gradient (``make_normals_pass``): n_i = sum_j V_j grad W_ij + sum_k V_k grad W_ik (wall particles k count
   as fluid, c = 1, so a wetted wall is not a free surface). With c = 1 on every particle Morris's difference form
   sum_j V_j (c_j - c_i) grad W_ij vanishes; the plain sum is the gradient of the smoothed colour at a fluid particle,
   pointing into the fluid. In the continuum that gradient is even about the interface, so the fluid side carries
   exactly half of the delta: int_fluid |grad c| dn = 1/2. On the resting lattice this holds exactly with the
   lattice gradient correction (``Model.gradient_scale``), whatever h/dx: the layers' |n_i| dx sum to 1/2
   (tests/terms/test_surface_tension.py). The force takes the other half too (``FLUID_SIDE_FACTOR`` = 2): in a
   two-phase flow it would act on the other phase, and the void has none.
2. curvature (``make_curvature_pass``), where the normal is reliable, |n_i| h >= ``RELIABLE_NORMAL``, from the
   reliable fluid neighbours j, with the outward unit normals m_i = -n_i / |n_i|:
       k_i = (d - 1) sum_j (m_j - m_i) . x_ji w_ij / sum_j |x_ji - (x_ji . m_i) m_i|^2 w_ij,
       w_ij = V_j |grad W_ij| / r_ij.
   This is Adami et al.'s reproducing divergence (kappa = d sum_j (m_j - m_i) . x_ji w_ij / sum_j r_ij^2 w_ij) with
   its normalisation taken in the tangent plane: the reliable neighbours of a surface particle form a band one or
   two particles thick, almost all tangential, where the isotropic normalisation reads d / R for a circle of radius
   R instead of (d - 1) / R (twice the curvature in 2D). The tangential form is exact for a sphere or a circle
   whatever the band's thickness (m_j - m_i = P_i x_ji / R, P_i the tangential projector). k_i is the curvature of
   the level surface through x_i; the fluid's surface lies dx/2 further out (a particle's centre is half a spacing
   inside the fluid it stands for), where the parallel surface has kappa_i = k_i / (1 + k_i (dx/2) / (d - 1)).
   kappa > 0 where the fluid is convex.
3. the band (``make_band_curvature_pass``): every particle with a colour gradient takes the Shepard mean of the
   curvatures estimated around it (kernel-weighted, over the particles of step 2), so the whole delta (step 1's
   layers, not only the reliable ones) carries the surface's curvature, as CSF intends (kappa constant along the
   normal across the interface).

The acceleration (hooks): a_i = FLUID_SIDE_FACTOR sigma kappa_i n_i / rho0, summed pair by pair as
2 sigma kappa_i / rho0 V_j grad W_ij over fluid and wall neighbours in WCSPH's acceleration pass. A resting droplet
then has the Laplace pressure sigma (d - 1) / R inside (warpsph.validation.droplet: within 4 % at R = 10 dx).
The curvature needs h >= ``MIN_SUPPORT_RATIO`` dx (``SUPPORT_RATIO`` when not given). DFSPH is refused: its surface
particles carry no pressure (deficient summation density) and the droplet comes apart. sigma is compiled in.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import warp as wp

from ..boundary.walls import Walls
from ..neighbours.engine import LoopForm, Neighbours, fluid_neighbours, thread_particle, wall_neighbours
from .base import Term, TermContext, TermFields, TermHooks

#: the force's factor for the missing side of the interface: the fluid side carries half of the surface delta
FLUID_SIDE_FACTOR = 2.0
#: |n_i| h above which a colour gradient's direction is a surface normal (a flat lattice surface has 1 at h = 2 dx,
#: 1.27 at 3 dx, the layer below it 0 and 0.23; the bulk of a settled droplet stays below 0.02 at h = 3 dx)
RELIABLE_NORMAL = 0.5
#: sum_j |x_ji,t|^2 w_ij below which the reliable neighbours have too little tangential spread for a curvature
#: (a full neighbourhood has d - 1)
MIN_TANGENTIAL_MOMENT = 0.05
#: |n_i| h below which a particle is in the bulk: no curvature is spread to it (its force would be ~0 anyway)
BULK_NORMAL = 0.01

#: h/dx of a scene with the CSF surface tension when ``support_ratio`` is not given: the curvature of step 2 needs
#: more neighbours than the default h = 2 dx gives (there the normals of a lattice surface point along the lattice
#: and a lattice droplet's curvature comes out 2-3 times too large and diverges; docs/physics.md#surface-tension)
SUPPORT_RATIO = 3.0
#: the smallest h/dx accepted with the CSF surface tension (a lattice droplet at 2.5 dx settles within 1 % of the
#: Laplace pressure; 2 dx diverges)
MIN_SUPPORT_RATIO = 2.5


def default_numerics(scene, numerics: dict) -> dict:
    """``numerics`` (Scene.build keywords) with ``support_ratio`` = SUPPORT_RATIO where ``scene`` has a surface
    tension of the CSF model and no support ratio is given."""
    csf = numerics.get("surface_tension_model", "csf") == "csf"
    if getattr(scene, "surface_tension", 0.0) > 0.0 and csf and numerics.get("support_ratio") is None:
        return {**numerics, "support_ratio": SUPPORT_RATIO}
    return numerics


def capillary_speed(scene, support_radius: float) -> float:
    """The capillary velocity sqrt(sigma kappa / rho0) in m/s of the smallest droplet the kernel resolves, kappa =
    (d - 1) / h (h the support radius, m), with sigma the larger of ``scene``'s surface tension and work of adhesion
    (N/m); 0 without either. A lattice start has features that small (the steps of a lattice circle, the corners of a
    block), which the surface tension drives at about this speed; the builder's c0 is 10 times it where nothing else
    sets the flow's speed, which also keeps WCSPH's step below Brackbill et al.'s capillary limit
    sqrt(rho dx^3 / (2 pi sigma)) at any droplet size (docs/physics.md#surface-tension). The graphics model's is
    ``warpsph.terms.cohesion.capillary_speed``."""
    sigma = max(float(getattr(scene, "surface_tension", 0.0)), float(getattr(scene, "adhesion", 0.0)))
    if not sigma > 0.0:
        return 0.0
    return math.sqrt(sigma * (scene.dim - 1) / (scene.rest_density * float(support_radius)))


@wp.struct
class SurfaceContext:
    """What the surface pre-passes' pairs read."""

    masses: wp.array(dtype=wp.float32)  # kg, (N,)
    densities: wp.array(dtype=wp.float32)  # kg/m^3, (N,)
    wall_volumes: wp.array(dtype=wp.float32)  # m^dim, (Nb,)
    fields: TermFields
    m_i: wp.vec3  # outward unit normal of particle i (curvature pass)
    h: float  # m
    rest_density: float  # kg/m^3
    grad_scale: float  # Model.gradient_scale


@functools.cache
def make_normals_pass(cfg, walls_in_colour: bool, rest_volumes: bool):
    """Pre-pass: the colour-field gradient n_i = sum_j V_j grad W_ij (+ sum_k V_k grad W_ik of the walls with
    ``walls_in_colour``) into ``fields.normals`` (1/m; step 1 of the module docstring), V_j = m_j / rho0 with
    ``rest_volumes``, else m_j / rho_j."""
    kf = cfg.kernel_functions()
    form = LoopForm.of(cfg)
    with_walls = walls_in_colour and cfg.has_boundary

    @wp.func(module="unique")
    def colour_fluid_pair(n: wp.vec3, ctx: SurfaceContext, j: int, x_ij: wp.vec3, r: float, slot: int) -> wp.vec3:
        rho_j = ctx.densities[j]
        if wp.static(rest_volumes):
            rho_j = ctx.rest_density
        return n + (ctx.masses[j] / rho_j * ctx.grad_scale) * wp.static(kf.grad_w)(x_ij, r, ctx.h)

    @wp.func(module="unique")
    def colour_wall_pair(n: wp.vec3, ctx: SurfaceContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> wp.vec3:
        return n + (ctx.wall_volumes[k] * ctx.grad_scale) * wp.static(kf.grad_w)(x_ik, r, ctx.h)

    fluid_sum = fluid_neighbours(form, colour_fluid_pair)
    wall_sum = wall_neighbours(form, colour_wall_pair)

    @cfg.pass_kernel()
    def surface_normals_pass(nb: Neighbours, positions: wp.array(dtype=wp.vec3), masses: wp.array(dtype=wp.float32),
                             densities: wp.array(dtype=wp.float32), walls: Walls, grad_scale: float,
                             rest_density: float, fields: TermFields):
        i = thread_particle(nb, wp.tid())
        ctx = SurfaceContext()
        ctx.masses = masses
        ctx.densities = densities
        ctx.wall_volumes = walls.volumes
        ctx.h = nb.h
        ctx.rest_density = rest_density
        ctx.grad_scale = grad_scale
        x_i = positions[i]
        n = fluid_sum(nb, positions, i, x_i, wp.vec3(0.0), ctx)
        if wp.static(with_walls):
            n = wall_sum(nb, i, x_i, n, ctx)
        fields.normals[i] = n

    return surface_normals_pass


@wp.func
def reliable_normal(n: wp.vec3, h: float) -> bool:
    """Whether the colour gradient n (1/m) is a surface normal: |n| h >= RELIABLE_NORMAL."""
    return wp.length(n) * h >= wp.static(RELIABLE_NORMAL)


@wp.func
def tangential_curvature_pair(acc: wp.vec2, m_i: wp.vec3, m_j: wp.vec3, x_ij: wp.vec3, r: float, grad_w: wp.vec3,
                              v_j: float) -> wp.vec2:
    """One pair's (numerator, denominator) of step 2's curvature: w = V_j |grad W| / r (grad_w = grad_i W(x_ij),
    1/m^(d+1); v_j m^d), numerator (m_j - m_i) . x_ji w (1/m), denominator |x_ji - (x_ji . m_i) m_i|^2 w
    (dimensionless)."""
    w = -v_j * wp.dot(grad_w, x_ij) / (r * r)  # V_j |dW/dr| / r >= 0: grad W points from x_i towards x_j
    x_ji = -x_ij
    t = x_ji - wp.dot(x_ji, m_i) * m_i
    return acc + wp.vec2(wp.dot(m_j - m_i, x_ji) * w, wp.dot(t, t) * w)


@wp.func
def curvature_from_sums(sums: wp.vec2, dim: int, depth: float) -> wp.vec2:
    """(kappa in 1/m, weight 1) of the fluid's surface from step 2's sums, or (0, 0) where the tangential moment is
    below MIN_TANGENTIAL_MOMENT. The sums give the curvature k of the level surface through the particle; the
    fluid's surface lies ``depth`` (m) further out, where a parallel surface has k / (1 + k depth / (d - 1))
    (exact for a sphere or a circle; the factor is kept >= 1/2, a concave radius below twice the depth being
    unresolved)."""
    if sums[1] < wp.static(MIN_TANGENTIAL_MOMENT):
        return wp.vec2(0.0, 0.0)
    k = float(dim - 1) * sums[0] / sums[1]
    return wp.vec2(k / wp.max(1.0 + k * depth / float(dim - 1), 0.5), 1.0)


@functools.cache
def make_curvature_pass(cfg, depth_ratio: float):
    """Pre-pass: each reliable particle's curvature from its reliable fluid neighbours (step 2), taken to the fluid's
    surface ``depth_ratio`` h further out, into ``fields.curvature_estimates`` ((kappa 1/m, weight))."""
    kf = cfg.kernel_functions()
    form = LoopForm.of(cfg)

    @wp.func(module="unique")
    def curvature_fluid_pair(acc: wp.vec2, ctx: SurfaceContext, j: int, x_ij: wp.vec3, r: float,
                             slot: int) -> wp.vec2:
        n_j = ctx.fields.normals[j]
        if reliable_normal(n_j, ctx.h):
            grad_w = ctx.grad_scale * wp.static(kf.grad_w)(x_ij, r, ctx.h)
            acc = tangential_curvature_pair(acc, ctx.m_i, -wp.normalize(n_j), x_ij, r, grad_w,
                                            ctx.masses[j] / ctx.rest_density)
        return acc

    fluid_sum = fluid_neighbours(form, curvature_fluid_pair)

    @cfg.pass_kernel()
    def surface_curvature_pass(nb: Neighbours, positions: wp.array(dtype=wp.vec3), masses: wp.array(dtype=wp.float32),
                               densities: wp.array(dtype=wp.float32), walls: Walls, grad_scale: float,
                               rest_density: float, fields: TermFields):
        i = thread_particle(nb, wp.tid())
        n_i = fields.normals[i]
        estimate = wp.vec2(0.0, 0.0)
        if reliable_normal(n_i, nb.h):
            ctx = SurfaceContext()
            ctx.masses = masses
            ctx.densities = densities
            ctx.fields = fields
            ctx.m_i = -wp.normalize(n_i)
            ctx.h = nb.h
            ctx.rest_density = rest_density
            ctx.grad_scale = grad_scale
            sums = fluid_sum(nb, positions, i, positions[i], wp.vec2(0.0, 0.0), ctx)
            estimate = curvature_from_sums(sums, wp.static(cfg.dim), wp.static(depth_ratio) * nb.h)
        fields.curvature_estimates[i] = estimate

    return surface_curvature_pass


@functools.cache
def make_band_curvature_pass(cfg):
    """Pre-pass: every particle with a colour gradient (|n_i| h >= BULK_NORMAL) takes the Shepard mean of the
    curvature estimates of itself and its fluid neighbours (step 3) into ``fields.curvatures`` (1/m; 0 where none
    was estimated)."""
    kf = cfg.kernel_functions()
    form = LoopForm.of(cfg)

    @wp.func(module="unique")
    def band_fluid_pair(acc: wp.vec2, ctx: SurfaceContext, j: int, x_ij: wp.vec3, r: float, slot: int) -> wp.vec2:
        e = ctx.fields.curvature_estimates[j]
        w = e[1] * ctx.masses[j] / ctx.rest_density * wp.static(kf.w)(r, ctx.h)
        return acc + wp.vec2(w * e[0], w)

    fluid_sum = fluid_neighbours(form, band_fluid_pair)

    @cfg.pass_kernel()
    def surface_band_curvature_pass(nb: Neighbours, positions: wp.array(dtype=wp.vec3),
                                    masses: wp.array(dtype=wp.float32), densities: wp.array(dtype=wp.float32),
                                    walls: Walls, grad_scale: float, rest_density: float, fields: TermFields):
        i = thread_particle(nb, wp.tid())
        kappa = 0.0
        if wp.length(fields.normals[i]) * nb.h >= wp.static(BULK_NORMAL):
            ctx = SurfaceContext()
            ctx.masses = masses
            ctx.densities = densities
            ctx.fields = fields
            ctx.h = nb.h
            ctx.rest_density = rest_density
            e = fields.curvature_estimates[i]
            w_self = e[1] * masses[i] / rest_density * wp.static(kf.w)(0.0, nb.h)
            sums = fluid_sum(nb, positions, i, positions[i], wp.vec2(w_self * e[0], w_self), ctx)
            if sums[1] > 0.0:
                kappa = sums[0] / sums[1]
        fields.curvatures[i] = kappa

    return surface_band_curvature_pass


@dataclass(frozen=True)
class SurfaceTension(Term):
    """The continuum surface force of the fluid side (module docstring) with the surface tension ``sigma`` (N/m,
    compiled in); ``walls_in_colour``: wall particles count as fluid in the colour field."""

    name = "surface_tension"
    solvers = ("wcsph",)
    sigma: float = 0.0
    walls_in_colour: bool = True
    #: the depth of the outermost particles' centres below the fluid's surface over h: dx / 2 / h
    depth_ratio: float = 0.25

    def __post_init__(self):
        if not self.sigma > 0.0:
            raise ValueError(f"SurfaceTension.sigma must be > 0 (N/m); got {self.sigma!r}")

    @classmethod
    def from_setup(cls, setup):
        """On where the fluid has a surface tension and ``surface_tension_model="csf"`` (the default); WCSPH only,
        with h/dx >= MIN_SUPPORT_RATIO."""
        n = setup.numerics
        if not setup.surface_tension > 0.0 or n.surface_tension_model != "csf":
            return None
        if n.solver != "wcsph":
            raise ValueError(f"surface_tension_model='csf' needs solver='wcsph': with solver={n.solver!r} the "
                             f"surface particles carry no pressure (their summation density is deficient) and a "
                             f"droplet comes apart under the surface force (docs/physics.md#surface-tension); use "
                             f"solver='wcsph', or surface_tension_model='akinci2013' (graphics-style)")
        if n.support_ratio < MIN_SUPPORT_RATIO:
            raise ValueError(f"support_ratio must be at least {MIN_SUPPORT_RATIO:g} with surface_tension_model='csf' "
                             f"(got {n.support_ratio:g}): the curvature needs the neighbours; leave support_ratio "
                             f"unset for {SUPPORT_RATIO:g}")
        return cls(sigma=float(setup.surface_tension), walls_in_colour=bool(setup.has_boundary),
                   depth_ratio=0.5 / float(setup.numerics.support_ratio))

    @property
    def reads(self) -> tuple[str, ...]:
        return ("fields",)

    def prepasses(self, cfg) -> tuple:
        return (make_normals_pass(cfg, self.walls_in_colour, True), make_curvature_pass(cfg, self.depth_ratio),
                make_band_curvature_pass(cfg))

    def hooks(self, kernel) -> TermHooks:
        return _hooks(self, kernel)


@functools.cache
def _hooks(term: SurfaceTension, kf) -> TermHooks:
    coefficient = FLUID_SIDE_FACTOR * term.sigma  # N/m

    @wp.func(module="unique")
    def surface_tension_fluid_pair(a: wp.vec3, tc: TermContext, j: int, x_ij: wp.vec3, r: float, grad_w: wp.vec3,
                                   m_j: float, rho_j: float) -> wp.vec3:
        kappa_i = tc.fields.curvatures[tc.i]
        rho0 = tc.rest_density
        return a + (wp.static(coefficient) * kappa_i / rho0 * m_j / rho0) * grad_w  # rest volumes (docstring)

    @wp.func(module="unique")
    def surface_tension_wall_pair(a: wp.vec3, tc: TermContext, k: int, x_ik: wp.vec3, r: float, grad_w: wp.vec3,
                                  m_k: float, rho_k: float) -> wp.vec3:
        kappa_i = tc.fields.curvatures[tc.i]
        return a + (wp.static(coefficient) * kappa_i / tc.rest_density * m_k / rho_k) * grad_w  # V_k = m_k / rho_k

    if term.walls_in_colour:
        return TermHooks(fluid_acceleration=surface_tension_fluid_pair, wall_acceleration=surface_tension_wall_pair)
    return TermHooks(fluid_acceleration=surface_tension_fluid_pair)
