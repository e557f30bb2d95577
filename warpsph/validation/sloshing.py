"""Sloshing in a rectangular tank: the period of the free-surface elevation at a wall after a small sideways
oscillation of the tank, against the first sloshing mode of linear theory.

Set-up (2D): a tank L = 0.4 m long and 2 d high with water d = 0.1 m deep. The tank oscillates sideways,
x_tank = A sin(omega_1 t) with A = 2.5 mm, for EXCITATION_PERIODS periods of the first mode (``warpsph.motion.
Oscillation`` with ``duration``: it stops where it started), then stands still while the water sloshes freely for
FREE_PERIODS periods.

Reference: the first mode of a rectangular tank, omega_1^2 = g k tanh(k d) with k = pi / L (the linear dispersion
relation with half a wavelength across the tank): T_1 = 2 pi / omega_1 = 0.884 s here.

Measurement: the elevation at the left wall, eta(t) = the highest y of the fluid particles within w = 1.5 dx of
the wall's face, + dx/2 - d (the particles at a wall move up and down with the surface there: a column's mass would
change only by whole particles crossing into it), sampled SAMPLES_PER_PERIOD times a period; after the tank stops and
SETTLE_PERIODS more periods, the mean interval between its upward zero crossings (about its mean, linearly
interpolated) and the period of a damped sinusoid fitted to it, eta ~ e^{-lambda t} (a cos(omega t) + b sin(omega t))
+ c (least squares over a grid of omega and lambda), measure its period; the fit's is the result (it uses the
whole record, which the crossings of a small, decaying elevation read with noise). Result: |T / T_1 - 1|, target
TOLERANCE = 5 %. Details: the zero-crossing period and the number of periods, the elevation's amplitude and its decay
per period, the right wall's elevation (opposite in phase in the first mode: their correlation), and the same fit to
the first mode's amplitude from the mass moment of every particle (``first_mode_elevation``), which no single
particle at the wall can disturb.

Numerics: the case runs with NUMERICS (h = 3 dx, alpha = 0.02, no density diffusion; a run's own numerics take
precedence), as the wave maker does (``warpsph.validation.wavemaker``). At the default h = 2 dx the kernel reaches
only the 8 nearest lattice neighbours, and the wave's shear of the lattice feeds its energy into particle noise:
the free mode decays by up to 60 % a period and its period scatters from 0.90 to 1.00 T_1 with the amplitude,
worse at d/20 than at d/10 (docs/moving_boundaries.md#numerics-for-waves). What was measured (CPU;
docs/moving_boundaries.md#validation): T / T_1 = 0.978 at d/10 and 0.985 at d/20 (from the mass moment 0.978 and
0.986); at h = 2 dx 0.947 and 0.922.

Levels: d / dx = 10, 20, 40, 80.
"""

from __future__ import annotations

import math

import numpy as np

from ..motion import Oscillation
from ..scene import Scene
from ._common import Stopwatch, check_level, check_numerics, counting_clamps, figure_name, save_figure, tag_results
from .report import CaseResult

LENGTH = 0.4  # L, m
DEPTH = 0.1  # d, m
G = 9.81
AMPLITUDE = 0.0025  # A, m: the tank's sideways excursion
EXCITATION_PERIODS = 2
SETTLE_PERIODS = 0.5  # after the tank stops, before the reading starts
FREE_PERIODS = 5
SAMPLES_PER_PERIOD = 20
DIVISIONS = (10, 20, 40, 80)  # d / dx per level
#: the numerics the case runs with unless a run passes its own (see the module docstring)
NUMERICS = {"alpha": 0.02, "density_diffusion": 0.0, "support_ratio": 3.0}
#: the target on the period (the task's 5 %)
TOLERANCE = 0.05


def first_mode(length: float = LENGTH, depth: float = DEPTH, g: float = G) -> float:
    """omega_1 in rad/s: omega^2 = g k tanh(k d) with k = pi / L."""
    k = math.pi / length
    return math.sqrt(g * k * math.tanh(k * depth))


def surface_height(positions: np.ndarray, lower: float, upper: float, spacing: float) -> float:
    """The free surface's height over lower <= x < upper (m): the highest particle's y there + spacing / 2
    (positions (N, dim) m); NaN without a particle there."""
    sel = (positions[:, 0] >= lower) & (positions[:, 0] < upper)
    return float(positions[sel, 1].max() + 0.5 * spacing) if np.any(sel) else math.nan


def first_mode_elevation(positions: np.ndarray, masses: np.ndarray, length: float = LENGTH) -> float:
    """The first mode's surface amplitude a_1 (m) of eta = a_1 cos(pi x / L) + ...: 2 sum_i m_i cos(k x_i) y_i /
    sum_i m_i with k = pi / L (positions (N, dim) m, masses (N,) kg). The mass moment is rho int cos(k x) (d + eta)^2
    / 2 dx = rho d a_1 L / 2 to first order in eta (zero at rest), a sum over every particle rather than one
    particle at a wall."""
    k = math.pi / length
    return float(2.0 * np.sum(masses * np.cos(k * positions[:, 0]) * positions[:, 1]) / np.sum(masses))


def upward_crossings(times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The times (s) where ``values`` (about their mean) cross zero going up, linearly interpolated."""
    v = values - values.mean()
    k = np.nonzero((v[:-1] < 0.0) & (v[1:] >= 0.0))[0]
    return times[k] - v[k] * (times[k + 1] - times[k]) / (v[k + 1] - v[k])


def damped_sinusoid(times: np.ndarray, values: np.ndarray, omega: float) -> tuple[float, float]:
    """(omega_fit rad/s, lambda 1/s) of the least-squares fit values ~ e^{-lambda (t - t_0)} (a cos(omega t) +
    b sin(omega t)) + c: a grid over omega in [0.6, 1.4] ``omega`` and lambda in [0, 2 omega / pi], refined once
    around the best pair."""
    t0 = times[0]

    def misfit(w, lam):
        e = np.exp(-lam * (times - t0))
        m = np.stack([e * np.cos(w * times), e * np.sin(w * times), np.ones_like(times)], 1)
        c, *_ = np.linalg.lstsq(m, values, rcond=None)
        return float(np.sum((m @ c - values) ** 2))

    ws, lams = np.linspace(0.6 * omega, 1.4 * omega, 161), np.linspace(0.0, 2.0 * omega / math.pi, 41)
    for _ in range(2):
        best = min((misfit(w, lam), w, lam) for w in ws for lam in lams)
        dw, dl = ws[1] - ws[0], lams[1] - lams[0]
        ws = np.linspace(best[1] - dw, best[1] + dw, 41)
        lams = np.linspace(max(best[2] - dl, 0.0), best[2] + dl, 21)
    return best[1], best[2]


def simulate(spacing: float, device=None, **numerics) -> dict:
    """The sloshing run at ``spacing`` (m); ``numerics``: Scene.build keywords. Returns the sampled times (s) and
    elevations (m) at both walls and the run's figures."""
    import warp as wp

    wp.config.quiet = True
    omega = first_mode()
    period = 2.0 * math.pi / omega
    scene = Scene(dim=2, spacing=spacing)
    scene.add_tank((0.0, 0.0), (LENGTH, 2.0 * DEPTH),
                   motion=Oscillation("x", AMPLITUDE, omega / (2.0 * math.pi), duration=EXCITATION_PERIODS * period))
    scene.add_fluid_block((0.0, 0.0), (LENGTH, DEPTH))
    sim = scene.build(device=device, **counting_clamps(numerics))
    width = 1.5 * spacing
    clock = Stopwatch()
    masses = sim.state.masses.numpy()[sim._order()].astype(np.float64)
    times, left, right, mode = [], [], [], []
    end = (EXCITATION_PERIODS + SETTLE_PERIODS + FREE_PERIODS) * period
    frame = period / SAMPLES_PER_PERIOD
    k = 0
    while True:
        t = k * frame
        if t > end + 1e-9:
            break
        sim.advance_to(t)
        if t >= EXCITATION_PERIODS * period - 1e-9:  # the tank stands at its rest place again
            x = sim.positions().astype(np.float64)
            times.append(t)
            left.append(surface_height(x, 0.0, width, spacing) - DEPTH)
            right.append(surface_height(x, LENGTH - width, LENGTH, spacing) - DEPTH)
            mode.append(first_mode_elevation(x, masses))
        k += 1
    return {"sim": sim, "wall": clock.elapsed, "period": period, "times": np.array(times),
            "left": np.array(left), "right": np.array(right), "mode": np.array(mode)}


def run(level: int = 0, device=None, out_dir=None, numerics: dict | None = None) -> list[CaseResult]:
    """The sloshing tank at ``level``; ``numerics``: Scene.build keywords on top of NUMERICS, recorded in the
    details and marked in the case name (``sloshing_2d_period[dfsph]``)."""
    level = check_level(level, len(DIVISIONS) - 1)
    numerics = check_numerics(numerics)
    spacing = DEPTH / DIVISIONS[level]
    out = simulate(spacing, device, **{**NUMERICS, **numerics})
    sim, period, t, left, right = out["sim"], out["period"], out["times"], out["left"], out["right"]
    start = (EXCITATION_PERIODS + SETTLE_PERIODS) * period
    sel = t >= start - 1e-9
    crossings = upward_crossings(t[sel], left[sel])
    crossing_period = float(np.mean(np.diff(crossings))) if len(crossings) >= 2 else math.nan
    omega_fit, damping = damped_sinusoid(t[sel], left[sel], 2.0 * math.pi / period)
    measured = 2.0 * math.pi / omega_fit
    value = abs(measured / period - 1.0)
    mode = out["mode"][sel]
    mode_omega, mode_damping = damped_sinusoid(t[sel], mode, 2.0 * math.pi / period)
    amplitudes = []
    for c0, c1 in zip(crossings[:-1], crossings[1:]):
        window = (t >= c0) & (t < c1)
        amplitudes.append(0.5 * float(np.ptp(left[window])))
    decay = float(np.mean(np.array(amplitudes[1:]) / np.array(amplitudes[:-1]))) if len(amplitudes) > 1 else math.nan
    details = {"depth_over_dx": DIVISIONS[level], "T1_theory_s": period, "T_measured_s": measured,
               "T_zero_crossings_s": crossing_period, "fit_damping_1_s": damping,
               "T_first_mode_s": 2.0 * math.pi / mode_omega, "first_mode_damping_1_s": mode_damping,
               "first_mode_amplitude_m": 0.5 * float(np.ptp(mode)),
               "periods_measured": max(len(crossings) - 1, 0), "amplitude_m": amplitudes,
               "amplitude_ratio_per_period": decay, "tank_amplitude_m": AMPLITUDE,
               "wall_correlation": float(np.corrcoef(left[sel], right[sel])[0, 1]),
               "numerics_used": {**NUMERICS, **numerics},
               "substeps": sim.substeps, "clamped": sim.clamped_count}

    def draw(fig):
        ax = fig.subplots(1, 1)
        ax.plot(t / period, left * 1e3, label="left wall")
        ax.plot(t / period, right * 1e3, label="right wall")
        for c in crossings:
            ax.axvline(c / period, color="0.85", lw=0.8)
        ax.set_xlabel("t / T_1")
        ax.set_ylabel("eta (mm)")
        ax.legend()
        ax.set_title(f"sloshing, d/dx = {DIVISIONS[level]}: T / T_1 = {measured / period:.4f}")
    path, note = save_figure(out_dir, figure_name("sloshing_2d", numerics), draw)
    if note:
        details["figure_note"] = note
    result = CaseResult(case="sloshing_2d_period", metric="|T / T_1 - 1|", value=value, tolerance=TOLERANCE,
                        spacing=spacing, particles=sim.fluid_count, wall_time=out["wall"],
                        device=str(sim.model.device), details=details, figure=path,
                        definition="Free sloshing after the tank's sideways oscillation: the period of a damped "
                                   "sinusoid fitted to the elevation at the left wall against "
                                   "T_1 = 2 pi / sqrt(g k tanh(k d)), k = pi / L.")
    return tag_results([result], numerics)
