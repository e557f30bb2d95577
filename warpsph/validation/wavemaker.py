"""A piston wave maker in a flat tank: the height and the period of the waves it makes, against linear wavemaker
theory.

Set-up (2D): water d = 0.1 m deep in a tank 2 m long; a piston (an obstacle box 3 dx thick, from the floor to 2 d)
at the left end moves as x = (S/2) sin(omega t) (``warpsph.motion.Oscillation``, stroke S = 2 A = 1 cm) at the
frequency of k d = 1: omega^2 = g k tanh(k d), f = 1.376 Hz, wavelength 0.628 m.

Reference (Biesel's transfer function of a piston; Dean & Dalrymple 1991, Water Wave Mechanics for Engineers and
Scientists, ch. 6, wavemaker theory): the progressive wave's
height H = S 2 (cosh 2kd - 1) / (sinh 2kd + 2kd) = 0.982 S, with k from omega^2 = g k tanh(k d), and the period of
the piston, T = 2 pi / omega.

Measurement: the surface elevation eta at the probes x_p = x_0 + PROBE_DEPTHS d from the piston's face at rest x_0
(eta = the fluid's column height, sum_i V_i K(x_i - x_p) with V_i = m_i / rho_i and K a Gaussian of width sigma =
1.5 dx that a wave of wavenumber k sees as exp(-(k sigma)^2 / 2), divided out; the resting column subtracted and its
height scaled to d: ``elevations``), sampled SAMPLES_PER_PERIOD times a period. Over the window
WINDOW (in periods: after the start-up transient has passed the probes, before anything the far wall reflects comes
back at sqrt(g d)) the elevation is fitted with a mean, the first and the second harmonic of omega; the first
harmonic's height 2 |a_1| is the measured H, and the period of a sinusoid fitted to eta with its frequency free
(``warpsph.validation.sloshing.damped_sinusoid``) is the measured period (the mean interval between upward zero
crossings in details).

Results, at the probe x_0 + 2 d (the first evanescent mode, k_1 d ~ 2.9, has decayed to under 1 % there):
``wavemaker_2d_height``: |H / H_theory - 1|, target HEIGHT_TOLERANCE = 10 %; ``wavemaker_2d_period``:
|T / T_piston - 1|, target PERIOD_TOLERANCE = 2 %. Details: H at every probe (the waves' decay along the tank,
which is the numerical dissipation), the second harmonic, the wavenumber from the first harmonic's phase between
the probes against k.

What was measured (CPU; docs/moving_boundaries.md#validation): the fluid next to the piston moves with the full
stroke (its first column's amplitude 0.999 S/2 at d/10); with WCSPH's NUMERICS (h = 3 dx, alpha = 0.02, no density
diffusion; a run's own numerics take precedence) H / H_theory = 0.94, 0.94, 0.97, 0.91 at 1, 2, 3, 5 d from the
piston at d/10 and 0.98, 0.98, 0.95, 0.95 at d/20, the period the piston's to 0.3 %, the wavenumber from the probes'
phases 9.9 and 9.8 1/m against 10. At the default h = 2 dx the kernel reaches only the 8 nearest lattice neighbours
and the waves lose their height along the tank to particle noise (d/10: 1.01, 0.91, 0.87, 0.81; no better at d/20;
docs/moving_boundaries.md#numerics-for-waves); the WCSPH defaults alpha = 0.1 and delta = 0.1 take 0.03 off at 2 d
and 0.08 at 5 d (d/10, h = 3 dx); DFSPH gives 0.85 at 2 d. DFSPH runs at its default h = 2 dx (at 3 dx it does
not keep a tank at rest; docs/physics.md#known-limits-of-dfsphs-pressure) without artificial viscosity, which is
what damps its waves (alpha 0.02: H / H_theory 0.77 at 2 d at level 0; alpha 0: 0.91, and 0.99 at d/20). Levels
d / dx = 10, 20, 40, 80 (H / dx = 1 to 8).
"""

from __future__ import annotations

import math

import numpy as np

from ..motion import Oscillation
from ..scene import Scene
from ._common import Stopwatch, check_level, check_numerics, counting_clamps, figure_name, save_figure, tag_results
from .report import CaseResult
from .sloshing import damped_sinusoid

DEPTH = 0.1  # d, m
LENGTH = 2.0  # the tank's length, m
G = 9.81
KD = 1.0  # k d of the waves made
STROKE = 0.01  # S = 2 A, m
GAP = 0.03  # m between the tank's wall and the piston's back at its rearmost
PROBE_DEPTHS = (1.0, 2.0, 3.0, 5.0)  # probes at x_0 + these times d
MEASURED_PROBE = 1  # the probe the results are read at (x_0 + 2 d)
WINDOW = (3.0, 6.0)  # periods: the fitted stretch of the record
SAMPLES_PER_PERIOD = 20
DIVISIONS = (10, 20, 40, 80)  # d / dx per level
#: the numerics the case runs with, by solver, unless a run passes its own (see the module docstring)
NUMERICS = {"wcsph": {"alpha": 0.02, "density_diffusion": 0.0, "support_ratio": 3.0},
            "dfsph": {"alpha": 0.0, "support_ratio": 2.0}}
#: the target on the wave height (the task's 10 %) and on the period
HEIGHT_TOLERANCE = 0.10
PERIOD_TOLERANCE = 0.02


def wavenumber(omega: float, depth: float = DEPTH, g: float = G) -> float:
    """k (1/m) of omega^2 = g k tanh(k d), by Newton's method from the deep-water guess."""
    k = max(omega * omega / g, omega / math.sqrt(g * depth))
    for _ in range(50):
        f = g * k * math.tanh(k * depth) - omega * omega
        df = g * math.tanh(k * depth) + g * k * depth / math.cosh(k * depth) ** 2
        step = f / df
        k -= step
        if abs(step) < 1e-14 * k:
            break
    return k


def biesel_height_over_stroke(kd: float) -> float:
    """H / S of a piston wave maker: 2 (cosh 2kd - 1) / (sinh 2kd + 2kd)."""
    return 2.0 * (math.cosh(2.0 * kd) - 1.0) / (math.sinh(2.0 * kd) + 2.0 * kd)


def column_heights(positions: np.ndarray, volumes: np.ndarray, probes: np.ndarray, sigma: float) -> np.ndarray:
    """sum_i V_i K(x_i - x_p) at each probe x_p (m), K a unit Gaussian of width ``sigma`` (m): the fluid column's
    height there (positions (N, dim) m, volumes (N,) m^dim)."""
    w = np.exp(-0.5 * ((positions[:, 0][None, :] - probes[:, None]) / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
    return w @ volumes


def elevations(heights: np.ndarray, smoothing: float = 1.0, depth: float = DEPTH) -> np.ndarray:
    """eta (m) from the column sums ``heights`` ((samples, probes), the first sample at rest): (heights - heights[0])
    d / heights[0] / ``smoothing``. A particle counts V_i = m_i / rho_i ~ dx^dim in the sum, the lattice it fills, so
    the sum is the column's height up to the start's compression and the sum's sampling of the free surface: the
    resting column, of depth d, calibrates both."""
    return (heights - heights[0]) * (depth / heights[0]) / smoothing


def harmonics(times: np.ndarray, values: np.ndarray, omega: float) -> np.ndarray:
    """Least-squares (mean, complex amplitude of omega, of 2 omega) of ``values`` at ``times``: values ~ mean +
    Re(a_1 e^{i omega t}) + Re(a_2 e^{2 i omega t})."""
    cols = [np.ones_like(times)]
    for n in (1, 2):
        cols += [np.cos(n * omega * times), np.sin(n * omega * times)]
    c, *_ = np.linalg.lstsq(np.stack(cols, 1), values, rcond=None)
    return np.array([c[0], c[1] - 1j * c[2], c[3] - 1j * c[4]])


def simulate(spacing: float, device=None, **numerics) -> dict:
    """The wave tank at ``spacing`` (m); ``numerics``: Scene.build keywords. Returns the sampled times (s), the
    elevations (m, (samples, probes)) and the run's figures."""
    import warp as wp

    wp.config.quiet = True
    k = KD / DEPTH
    omega = math.sqrt(G * k * math.tanh(KD))
    period = 2.0 * math.pi / omega
    amplitude = 0.5 * STROKE
    thickness = 3.0 * spacing
    back = GAP + amplitude  # the piston's back at rest
    x0 = back + thickness  # its face at rest
    scene = Scene(dim=2, spacing=spacing)
    scene.add_tank((0.0, 0.0), (LENGTH, 2.5 * DEPTH))
    scene.add_obstacle_box((back, 0.0), (x0, 2.0 * DEPTH), motion=Oscillation("x", amplitude, omega / (2 * math.pi)))
    scene.add_fluid_block((x0, 0.0), (LENGTH, DEPTH))
    sim = scene.build(device=device, **counting_clamps(numerics))
    probes = x0 + DEPTH * np.array(PROBE_DEPTHS)
    sigma = 1.5 * spacing
    clock = Stopwatch()
    times, heights = [], []
    end = WINDOW[1] * period
    for n in range(int(round(end / period * SAMPLES_PER_PERIOD)) + 1):
        sim.advance_to(n * period / SAMPLES_PER_PERIOD)
        x = sim.positions().astype(np.float64)
        volumes = sim.state.masses.numpy()[sim._order()].astype(np.float64) / sim.densities()
        times.append(sim.time)
        heights.append(column_heights(x, volumes, probes, sigma))
    heights = np.array(heights)
    smoothing = math.exp(-0.5 * (k * sigma) ** 2)  # what the Gaussian leaves of a wave of wavenumber k
    eta = elevations(heights, smoothing)
    column_scale = heights[0] / DEPTH
    return {"sim": sim, "wall": clock.elapsed, "times": np.array(times), "eta": eta, "probes": probes, "x0": x0,
            "omega": omega, "k": k, "period": period, "column_scale": column_scale}


def run(level: int = 0, device=None, out_dir=None, numerics: dict | None = None) -> list[CaseResult]:
    """The wave tank at ``level``; ``numerics``: Scene.build keywords on top of the solver's NUMERICS (recorded in
    the details and marked in the case name, ``wavemaker_2d_height[dfsph]``)."""
    level = check_level(level, len(DIVISIONS) - 1)
    numerics = check_numerics(numerics)
    spacing = DEPTH / DIVISIONS[level]
    used = {**NUMERICS.get(numerics.get("solver"), NUMERICS["wcsph"]), **numerics}  # build names a bad solver
    out = simulate(spacing, device, **used)
    sim, t, eta, omega, k, period = out["sim"], out["times"], out["eta"], out["omega"], out["k"], out["period"]
    theory = STROKE * biesel_height_over_stroke(KD)
    window = (t >= WINDOW[0] * period - 1e-9) & (t <= WINDOW[1] * period + 1e-9)
    fits = [harmonics(t[window], eta[window, j], omega) for j in range(len(PROBE_DEPTHS))]
    heights = [2.0 * abs(f[1]) for f in fits]
    height = heights[MEASURED_PROBE]
    v = eta[window, MEASURED_PROBE] - fits[MEASURED_PROBE][0].real
    tw = t[window]
    i = np.nonzero((v[:-1] < 0.0) & (v[1:] >= 0.0))[0]
    crossings = tw[i] - v[i] * (tw[i + 1] - tw[i]) / (v[i + 1] - v[i])
    crossing_period = float(np.mean(np.diff(crossings))) if len(crossings) >= 2 else math.nan
    measured_period = 2.0 * math.pi / damped_sinusoid(tw, v, omega)[0]
    phases = np.unwrap([-np.angle(f[1]) for f in fits])
    distances = out["probes"] - out["probes"][0]
    k_measured = float(np.polyfit(distances, phases, 1)[0]) if len(distances) > 1 else math.nan
    details = {"depth_over_dx": DIVISIONS[level], "height_over_dx": theory / spacing, "kd": KD,
               "frequency_Hz": omega / (2 * math.pi), "stroke_m": STROKE, "H_theory_m": theory,
               "H_over_theory_at_probes": [h / theory for h in heights],
               "probe_distances_over_d": list(PROBE_DEPTHS), "second_harmonic_over_H": [2 * abs(f[2]) / theory
                                                                                       for f in fits],
               "T_measured_s": measured_period, "T_zero_crossings_s": crossing_period, "T_piston_s": period,
               "k_theory_1_m": k,
               "k_from_probe_phases_1_m": k_measured, "window_periods": list(WINDOW),
               "numerics_used": used, "substeps": sim.substeps, "clamped": sim.clamped_count,
               "obstacle_penetrations": sim.obstacle_penetrations}

    def draw(fig):
        ax1, ax2 = fig.subplots(1, 2)
        for j, depth in enumerate(PROBE_DEPTHS):
            ax1.plot(t / period, eta[:, j] * 1e3, label=f"x0 + {depth:g} d")
        ax1.axvspan(*WINDOW, color="0.92")
        ax1.axhline(0.5 * theory * 1e3, color="k", ls="--", lw=0.8)
        ax1.axhline(-0.5 * theory * 1e3, color="k", ls="--", lw=0.8)
        ax1.set_xlabel("t / T")
        ax1.set_ylabel("eta (mm)")
        ax1.legend(fontsize=7)
        ax2.plot(PROBE_DEPTHS, [h / theory for h in heights], "o-")
        ax2.axhline(1.0, color="k", ls="--")
        ax2.set_xlabel("probe distance / d")
        ax2.set_ylabel("H / H_theory")
        ax2.set_title(f"piston wave maker, d/dx = {DIVISIONS[level]}")
    path, note = save_figure(out_dir, figure_name("wavemaker_2d", numerics), draw)
    if note:
        details["figure_note"] = note
    common = dict(spacing=spacing, particles=sim.fluid_count, wall_time=out["wall"], device=str(sim.model.device),
                  figure=path)
    results = [
        CaseResult(case="wavemaker_2d_height", metric="|H / H_theory - 1|", value=abs(height / theory - 1.0),
                   tolerance=HEIGHT_TOLERANCE, details=details, **common,
                   definition=f"Piston wave maker, k d = {KD:g}: the first harmonic's height at x0 + "
                              f"{PROBE_DEPTHS[MEASURED_PROBE]:g} d against Biesel's H = S 2 (cosh 2kd - 1) / "
                              "(sinh 2kd + 2kd)."),
        CaseResult(case="wavemaker_2d_period", metric="|T / T_piston - 1|", value=abs(measured_period / period - 1.0),
                   tolerance=PERIOD_TOLERANCE, details={"T_measured_s": measured_period, "T_piston_s": period,
                                                        "T_zero_crossings_s": crossing_period},
                   **common, definition="The period of a sinusoid fitted, frequency free, to the elevation at the same "
                                        "probe against the piston's period."),
    ]
    return tag_results(results, numerics)
