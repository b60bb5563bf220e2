"""Figures and numbers of docs/signal.md (the signal-level source and the DFS estimators).

Run from the repository root::

    /tmp/venv/bin/python docs/scripts/signal_figures.py

Writes ``docs/figures/signal-*.png`` and prints every number quoted in
``docs/signal.md``. Fixed seeds throughout: the output is reproducible.
"""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sdftrack.doppler import doppler_shift_hz
from sdftrack.measure.cues import doppler_spread_hz
from sdftrack.measure.dfs import (
    circular_moving_average,
    doppler_spectrum,
    estimate_dispersed,
    estimate_line,
    noise_density,
    sample_times_s,
    single_tone_crb_hz,
)
from sdftrack.scenario.load import load_scenario
from sdftrack.scenario.schema import MeasurementSpec, Scenario
from sdftrack.scenario.signal_schema import SignalSpec
from sdftrack.simulate.measurement import UavKinematics
from sdftrack.simulate.run import Geometry, _propagation, carrier_offset_hz, run_seed, simulate
from sdftrack.simulate.signal import receive, simulate_samples
from sdftrack.simulate.trajectory import SampledTrajectory
from sdftrack.types import Propagation

ROOT = Path(__file__).resolve().parents[2]
FIGURES = ROOT / "docs" / "figures"
FS_HZ, N = 1000.0, 1000
CARRIER_HZ = 900e6
STATE_NAMES = ("LOS", "OLOS", "NLOS")


def noisy_tones(frequency_hz, snr_db, rng):
    t = sample_times_s(N, FS_HZ)
    tones = np.exp(1j * (2 * np.pi * frequency_hz[:, None] * t + rng.uniform(0, 2 * np.pi, (len(frequency_hz), 1))))
    noise = rng.standard_normal((len(frequency_hz), 2 * N)) * np.sqrt(10 ** (-snr_db / 10) / 2)
    return tones + noise[:, :N] + 1j * noise[:, N:]


def crb_figure() -> None:
    rng = np.random.default_rng(2026)
    snrs_db = np.arange(-24.0, 41.0, 2.0)
    variants = {
        "Newton to the periodogram maximum, boxcar (default)": dict(window="boxcar", interpolation="newton"),
        "Newton, Hann window": dict(window="hann", interpolation="newton"),
        "quadratic on log-magnitude, boxcar, 2x padding": dict(window="boxcar", interpolation="quadratic"),
        "quadratic, boxcar, 8x padding": dict(window="boxcar", interpolation="quadratic", zero_padding=8),
        "Jacobsen + Candan correction, boxcar": dict(window="boxcar", interpolation="jacobsen"),
    }
    ratios = {name: [] for name in variants}
    reported = []
    for snr_db in snrs_db:
        frequency = rng.uniform(-150, 150, 300)
        samples = noisy_tones(frequency, snr_db, rng)
        crb = single_tone_crb_hz(10 ** (snr_db / 10), N, FS_HZ)
        for name, options in variants.items():
            estimate = estimate_line(samples, FS_HZ, **options)
            ratios[name].append(np.sqrt(np.mean((estimate.frequency_hz - frequency) ** 2)) / crb)
            if name.endswith("(default)"):
                reported.append(np.median(estimate.sigma_hz) / crb)
    print("## CRB ratio (RMS error / CRB), 300 tones per SNR, N = 1000, fs = 1 kHz")
    print("SNR dB | " + " | ".join(variants))
    for i, snr_db in enumerate(snrs_db):
        if snr_db in (-20, -16, -14, -12, -10, -6, 0, 10, 20, 30, 40):
            print(f"{snr_db:+.0f} | " + " | ".join(f"{ratios[name][i]:.2f}" for name in variants))
    print("median reported sigma / CRB (default):", " ".join(f"{r:.2f}" for r in reported))
    figure, axis = plt.subplots(figsize=(7.5, 4.5))
    for name in variants:
        axis.semilogy(snrs_db, ratios[name], marker="o", markersize=3, label=name)
    axis.semilogy(snrs_db, reported, "k--", label="reported sigma / CRB (default)")
    axis.axhline(1.5, color="grey", linestyle=":", label="1.5 x CRB")
    axis.set_xlabel("SNR per sample [dB]")
    axis.set_ylabel("RMS frequency error / CRB [-]")
    axis.set_ylim(0.5, 1e3)
    axis.set_title("Line estimator vs the single-tone CRB (N = 1000, Ts = 1 ms)")
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(FIGURES / "signal-crb.png", dpi=130)
    plt.close(figure)


def straight(start_m, velocity_mps, duration_s) -> SampledTrajectory:
    time_s = np.arange(0, duration_s + 0.04, 0.02)
    position = np.asarray(start_m, float) + np.outer(time_s, velocity_mps)
    return SampledTrajectory(time_s, position, np.tile(np.asarray(velocity_mps, float), (len(time_s), 1)))


def kinematics(uav, emitter, n_intervals, state) -> UavKinematics:
    time_s = np.arange(n_intervals) + 0.5
    position, velocity = uav.state_at(time_s)
    emitter_position, emitter_velocity = emitter.state_at(time_s)
    return UavKinematics(
        time_s, position, velocity, emitter_position, emitter_velocity, np.zeros(n_intervals),
        np.full(n_intervals, int(state)), uav, emitter,
    )  # fmt: skip


def spectra_figure() -> None:
    uav = straight((-1000.0, -2000.0, 300.0), (25.0, 0.0, 0.0), 10)
    emitter = straight((0.0, 0.0, 1.5), (0.0, 0.0, 0.0), 10)
    spec = MeasurementSpec(model="signal")
    figure, axes = plt.subplots(3, 1, figsize=(7.5, 7), sharex=True)
    for axis, state in zip(axes, Propagation, strict=True):
        k = kinematics(uav, emitter, 1, state)
        channel = simulate_samples(k, spec, CARRIER_HZ, np.random.default_rng(3 + state))
        true = doppler_shift_hz(k.emitter_position_m, k.emitter_velocity_mps, k.position_m, k.velocity_mps, CARRIER_HZ)
        spectrum = doppler_spectrum(channel.samples, FS_HZ, "hann", 1)
        smoothed = circular_moving_average(spectrum.psd, 5)
        floor = noise_density(spectrum)
        line = estimate_line(channel.samples, FS_HZ)
        dispersed = estimate_dispersed(channel.samples, FS_HZ)
        axis.semilogy(spectrum.frequency_hz, spectrum.psd[0], color="0.7", linewidth=0.6, label="periodogram (Hann)")
        axis.semilogy(spectrum.frequency_hz, smoothed[0], color="C0", label="smoothed, 5 Hz")
        axis.axhline(floor[0], color="C7", linestyle=":", label="noise floor (median / ln 2)")
        axis.axvline(true[0], color="k", linestyle="--", label="true DFS (interval centre)")
        axis.axvline(line.frequency_hz[0], color="C3", label="line estimate")
        axis.axvline(dispersed.centroid_hz[0], color="C2", label="centroid")
        axis.axvline(dispersed.peak_hz[0], color="C1", linestyle="-.", label="smoothed maximum")
        axis.set_ylabel("PSD [mW/Hz]")
        axis.set_title(f"{state.name}: Doppler spectrum of one 1 s interval (UAV 25 m/s, 2.2 km, 900 MHz)", fontsize=9)
        axis.set_xlim(-150, 150)
        axis.set_ylim(floor[0] / 10, spectrum.psd[0].max() * 10)
    axes[0].legend(fontsize=6, loc="upper left")
    axes[-1].set_xlabel("frequency - nominal carrier [Hz]")
    figure.tight_layout()
    figure.savefig(FIGURES / "signal-spectra.png", dpi=130)
    plt.close(figure)


def nlos_figure() -> None:
    emitter = straight((0.0, 0.0, 1.5), (0.0, 0.0, 0.0), 90)
    delays_s = np.array([0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 4.0]) * 1e-6
    speeds = np.array([5.0, 10.0, 15.0, 20.0, 25.0, 30.0])
    by_delay, by_speed = [], []
    for i, delay in enumerate(delays_s):
        k = kinematics(straight((-1000.0, -2000.0, 300.0), (25.0, 0.0, 0.0), 90), emitter, 60, Propagation.NLOS)
        spec = MeasurementSpec(model="signal", signal=SignalSpec(delay_spread_s=float(delay)))
        channel = simulate_samples(k, spec, CARRIER_HZ, np.random.default_rng(10 + i))
        by_delay.append(np.mean(doppler_spread_hz(channel.samples, FS_HZ)))
    for i, speed in enumerate(speeds):
        k = kinematics(straight((-1000.0, -2000.0, 300.0), (speed, 0.0, 0.0), 90), emitter, 60, Propagation.NLOS)
        channel = simulate_samples(k, MeasurementSpec(model="signal"), CARRIER_HZ, np.random.default_rng(20 + i))
        by_speed.append(np.mean(doppler_spread_hz(channel.samples, FS_HZ)))
    print("## NLOS RMS Doppler spread (UAV across the path at 2.2 km, static emitter, 60 intervals each)")
    print("delay spread us:", " ".join(f"{d * 1e6:g}" for d in delays_s))
    print("spread Hz:      ", " ".join(f"{s:.1f}" for s in by_delay))
    print("UAV speed m/s:  ", " ".join(f"{v:g}" for v in speeds))
    print("spread Hz:      ", " ".join(f"{s:.1f}" for s in by_speed))
    figure, (left, right) = plt.subplots(1, 2, figsize=(8, 3.5))
    left.semilogx(delays_s * 1e6, by_delay, marker="o")
    left.set_xlabel("RMS delay spread [us]")
    left.set_ylabel("mean RMS Doppler spread [Hz]")
    left.set_title("UAV 25 m/s", fontsize=9)
    right.plot(speeds, by_speed, marker="o")
    right.set_xlabel("UAV speed [m/s]")
    right.set_title("delay spread 0.5 us", fontsize=9)
    for axis in (left, right):
        axis.grid(True, alpha=0.3)
    figure.suptitle("NLOS: Doppler spread of the multi-elliptical channel (900 MHz)", fontsize=10)
    figure.tight_layout()
    figure.savefig(FIGURES / "signal-nlos-spread.png", dpi=130)
    plt.close(figure)


def nlos_estimator_table() -> None:
    """Centroid vs smoothed maximum in NLOS, UAV flying across or towards the path, emitter static or driving."""
    print("## NLOS DFS error, centroid vs smoothed maximum (2.2 km, UAV 25 m/s, 60 intervals each)")
    print("UAV | emitter | centroid RMS Hz | maximum RMS Hz | LOS line estimator RMS Hz (same geometry)")
    spec = MeasurementSpec(model="signal")
    for uav_name, uav_velocity in (("across", (25.0, 0.0, 0.0)), ("towards", (0.0, 25.0, 0.0))):
        for emitter_name, emitter_velocity in (("static", (0.0, 0.0, 0.0)), ("8 m/s north", (0.0, 8.0, 0.0))):
            uav = straight((-1000.0, -2000.0, 300.0), uav_velocity, 90)
            emitter = straight((0.0, 0.0, 1.5), emitter_velocity, 90)
            errors = []
            for state, seed in ((Propagation.NLOS, 30), (Propagation.LOS, 31)):
                k = kinematics(uav, emitter, 60, state)
                channel = simulate_samples(k, spec, CARRIER_HZ, np.random.default_rng(seed))
                truth = doppler_shift_hz(
                    k.emitter_position_m, k.emitter_velocity_mps, k.position_m, k.velocity_mps, CARRIER_HZ
                )
                if state == Propagation.NLOS:
                    dispersed = estimate_dispersed(channel.samples, FS_HZ)
                    errors += [dispersed.centroid_hz - truth, dispersed.peak_hz - truth]
                else:
                    errors.append(estimate_line(channel.samples, FS_HZ).frequency_hz - truth)
            rms = [np.sqrt(np.mean(e**2)) for e in errors]
            print(f"{uav_name} | {emitter_name} | {rms[0]:.2f} | {rms[1]:.2f} | {rms[2]:.3f}")


def signal_scenario(path: Path) -> Scenario:
    scenario = load_scenario(path)
    return scenario.model_copy(update={"measurement": scenario.measurement.model_copy(update={"model": "signal"})})


def paper_study(scenario: Scenario, runs: int) -> None:
    geometry = Geometry(scenario)
    states, cues, errors, sigmas = [], [], [], []
    for run in range(runs):
        started = time.perf_counter()
        simulation = simulate(scenario, run=run, geometry=geometry)
        if run == 0:
            print(f"simulate(paper.yaml, signal) run 0: {time.perf_counter() - started:.2f} s wall")
        states.append(simulation.true_propagation)
        cues.append(simulation.measurements.propagation_cue)
        errors.append(simulation.measurements.doppler_hz - simulation.true_doppler_hz)
        sigmas.append(simulation.measurements.doppler_sigma_hz)
        if run == 0:
            dfs_figure(simulation)
    state, cue, error, sigma = map(np.concatenate, (states, cues, errors, sigmas))
    print(f"## paper.yaml at signal level, runs 0..{runs - 1}: {len(state)} intervals")
    print("confusion matrix (rows true LOS/OLOS/NLOS, columns cue LOS/OLOS/NLOS):")
    matrix = np.zeros((3, 3), int)
    np.add.at(matrix, (state, cue), 1)
    for name, row in zip(STATE_NAMES, matrix, strict=True):
        print(f"  {name:5s} {row.tolist()}  recall {row[STATE_NAMES.index(name)] / row.sum():.3f}")
    print(f"  accuracy {np.trace(matrix) / matrix.sum():.3f}; LOS/OLOS vs NLOS accuracy "
          f"{np.mean((state == 2) == (cue == 2)):.3f}")  # fmt: skip
    print("DFS error by true state: RMS | median |e| | 95th pct |e| | median reported sigma | median |e|/sigma")
    for s, name in enumerate(STATE_NAMES):
        e, g = error[state == s], sigma[state == s]
        print(
            f"  {name:5s} n={len(e):5d} rms {np.sqrt(np.mean(e**2)):.3f} Hz | {np.median(np.abs(e)):.4f} | "
            f"{np.percentile(np.abs(e), 95):.3f} | {np.median(g):.4f} | {np.median(np.abs(e) / g):.2f}"
        )
    envelope_only = scenario.model_copy(
        update={
            "measurement": scenario.measurement.model_copy(
                update={"signal": scenario.measurement.signal.model_copy(update={"cue_k_factor": "envelope"})}
            )
        }
    )
    simulation = simulate(envelope_only, run=0, geometry=Geometry(envelope_only))
    matrix = np.zeros((3, 3), int)
    np.add.at(matrix, (simulation.true_propagation, simulation.measurements.propagation_cue), 1)
    print("confusion matrix with cue_k_factor: envelope (run 0):", matrix.tolist())
    # Centroid vs smoothed maximum and the energy detector on run 0's samples.
    rng = np.random.default_rng(run_seed(scenario, 0))
    rng_offset, _, *uav_rngs = rng.spawn(2 + len(geometry.uavs))
    time_s = geometry.time_s
    emitter_position, emitter_velocity = geometry.emitter.state_at(time_s)
    offset = carrier_offset_hz(scenario, time_s, rng_offset)
    centroid_error, peak_error, power_error, power_state, spread = [], [], [], [], []
    for uav, uav_rng in zip(geometry.uavs, uav_rngs, strict=True):
        rng_propagation, rng_source = uav_rng.spawn(2)
        position, velocity = geometry.uav_trajectories[uav.id].state_at(time_s)
        true_state = _propagation(geometry, uav, emitter_position, position, rng_propagation)
        k = UavKinematics(
            time_s, position, velocity, emitter_position, emitter_velocity, offset, true_state,
            geometry.uav_trajectories[uav.id], geometry.emitter,
        )  # fmt: skip
        # SignalSource.measure simulates one block of up to 524 intervals from the first child of its stream.
        channel = simulate_samples(k, scenario.measurement, scenario.carrier_hz, rng_source.spawn(1)[0])
        truth = doppler_shift_hz(emitter_position, emitter_velocity, position, velocity, scenario.carrier_hz, offset)
        nlos = true_state == Propagation.NLOS
        dispersed = estimate_dispersed(channel.samples[nlos], FS_HZ)
        centroid_error.append(dispersed.centroid_hz - truth[nlos])
        peak_error.append(dispersed.peak_hz - truth[nlos])
        spread.append(dispersed.spread_hz)
        output = receive(channel.samples, scenario.measurement.signal, channel.noise_power_dbm)
        expected = 10 * np.log10(10 ** (channel.signal_power_dbm / 10) + 10 ** (channel.noise_power_dbm / 10))
        power_error.append(output.power_dbm - expected)
        power_state.append(true_state)
    centroid_error, peak_error, spread = map(np.concatenate, (centroid_error, peak_error, spread))
    print("NLOS intervals of run 0, dispersed estimators on the same samples:")
    for name, e in (("centroid", centroid_error), ("smoothed maximum", peak_error)):
        print(f"  {name:17s} rms {np.sqrt(np.mean(e**2)):.2f} Hz, median |e| {np.median(np.abs(e)):.2f} Hz, "
              f"95th pct {np.percentile(np.abs(e), 95):.2f} Hz")  # fmt: skip
    print(f"  RMS Doppler spread: median {np.median(spread):.1f} Hz")
    power_error, power_state = np.concatenate(power_error), np.concatenate(power_state)
    print("energy detector minus simulated power (signal + noise) [dB], run 0:")
    for s, name in enumerate(STATE_NAMES):
        e = power_error[power_state == s]
        print(f"  {name:5s} mean {np.mean(e):+.2f} std {np.std(e):.2f} max|e| {np.max(np.abs(e)):.2f} "
              f"share within 1 dB {np.mean(np.abs(e) < 1):.3f}")  # fmt: skip


def dfs_figure(simulation) -> None:
    measurements = simulation.measurements
    figure, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    colours = {0: "C0", 1: "C2", 2: "C3"}
    for axis, uav in zip(axes, ("U1", "U4"), strict=True):
        rows = measurements.uav == uav
        time_s = measurements.time_s[rows]
        axis.plot(time_s, simulation.true_doppler_hz[rows], "k-", linewidth=0.8, label="true DFS")
        for state, colour in colours.items():
            sensed = rows & (measurements.propagation_cue == state)
            axis.plot(
                measurements.time_s[sensed], measurements.doppler_hz[sensed], ".", color=colour, markersize=3,
                label=f"estimated, cue {STATE_NAMES[state]}",
            )  # fmt: skip
        nlos = simulation.true_propagation[rows] == Propagation.NLOS
        axis.fill_between(time_s, 0, 1, where=nlos, transform=axis.get_xaxis_transform(), color="0.9", step="mid")
        axis.set_ylabel(f"{uav} DFS [Hz]")
    axes[0].legend(fontsize=7, ncol=2)
    axes[0].set_title("paper.yaml at signal level: DFS per 1 s interval (grey: true NLOS)", fontsize=10)
    axes[-1].set_xlabel("time [s]")
    figure.tight_layout()
    figure.savefig(FIGURES / "signal-paper-dfs.png", dpi=130)
    plt.close(figure)


def main() -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    crb_figure()
    spectra_figure()
    nlos_figure()
    nlos_estimator_table()
    paper = ROOT / "scenarios" / "paper.yaml"
    if paper.exists():
        paper_study(signal_scenario(paper), runs=5)
    else:
        print("scenarios/paper.yaml not found: skipped the scenario study")


if __name__ == "__main__":
    main()
