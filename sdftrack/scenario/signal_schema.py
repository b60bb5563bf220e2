"""Scenario fields of the signal-level simulation (measurement model `signal`).

The signal level simulates, for each UAV and each DFS interval, the complex
baseband samples of the emitter's carrier after down-conversion to the nominal
carrier, then estimates the DFS, its standard deviation, the received power and
a LOS/OLOS/NLOS cue from those samples (:mod:`sdftrack.simulate.signal`,
:mod:`sdftrack.measure.dfs`, :mod:`sdftrack.measure.cues`; rules in
``docs/signal.md``). The path loss, the excess loss per propagation state and
the shadowing are the scenario's ``measurement.power`` model; this section adds
the channel, the receiver and the estimators.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from sdftrack.scenario.limits import StrictModel

WindowName = Literal["boxcar", "hann", "hamming", "blackman"]


class SignalSpec(StrictModel):
    # --- receiver and waveform --------------------------------------------------
    sample_rate_hz: float = Field(
        1000.0,
        gt=0,
        description="Complex baseband sample rate after down-conversion to the nominal carrier [Hz]; also the "
        "receiver's noise bandwidth. It must exceed twice the largest |DFS| (max Doppler + carrier offset).",
    )
    waveform: Literal["carrier", "bpsk"] = Field(
        "carrier",
        description="`carrier`: unmodulated carrier; `bpsk`: phase modulation by random +-1 symbols with a "
        "residual carrier line (constant envelope).",
    )
    symbol_rate_hz: float = Field(100.0, gt=0, description="Symbol rate of the `bpsk` waveform [Hz].")
    carrier_power_fraction: float = Field(
        0.5,
        gt=0,
        le=1,
        description="Share of the `bpsk` signal power left in the residual carrier line, cos^2 of the "
        "modulation index [-].",
    )
    noise_figure_db: float = Field(6.0, ge=0, description="Receiver noise figure F [dB].")
    noise_power: Literal["thermal", "power_model"] = Field(
        "thermal",
        description="Which noise governs the samples: `thermal` is k T0 B F with B = `sample_rate_hz` and "
        "T0 = 290 K (`measurement.power.noise_floor_dbm` is then unused); `power_model` uses "
        "`measurement.power.noise_floor_dbm` as the noise power in the sampled band.",
    )

    # --- LOS / OLOS channel -----------------------------------------------------
    los_k_factor_db: float = Field(
        10.0, description="Rician K-factor in LOS: direct-path power over diffuse power [dB]."
    )
    olos_k_factor_db: float = Field(
        3.0,
        description="Rician K-factor in OLOS [dB]; the extra attenuation of OLOS is "
        "`measurement.power.olos_excess_loss_db`.",
    )
    diffuse_paths: int = Field(
        32,
        ge=1,
        description="Plane waves of the LOS/OLOS diffuse part: azimuths of arrival uniform around the UAV, "
        "horizontal, random phases, equal powers [-].",
    )

    # --- NLOS channel (multi-elliptical model) ----------------------------------
    delay_spread_s: float = Field(
        0.5e-6,
        gt=0,
        description="RMS delay spread of the exponential power-delay profile of NLOS scattering [s] (urban: 0.5-3 us).",
    )
    max_excess_delay_factor: float = Field(
        5.0, gt=0, description="Largest excess delay of an ellipse, in delay spreads [-]."
    )
    nlos_ellipses: int = Field(
        10, ge=1, description="Confocal ellipses (emitter and UAV at the foci) drawn per interval in NLOS [-]."
    )
    scatterers_per_ellipse: int = Field(16, ge=1, description="Scatterers on each ellipse [-].")
    scatterer_height_m: float = Field(
        10.0, ge=0, description="Height of the NLOS scatterers above the ground plane z = 0 [m]."
    )
    local_scatterers: int = Field(
        16, ge=0, description="Scatterers on a ring around the emitter in NLOS (0: none) [-]."
    )
    local_scatterer_power_fraction: float = Field(
        0.2, ge=0, le=1, description="Share of the NLOS power carried by the local scatterers [-]."
    )
    local_scatterer_radius_m: float = Field(
        20.0, gt=0, description="Radius of the local scatterer ring around the emitter [m]."
    )
    local_scatterer_concentration: float = Field(
        1.0,
        ge=0,
        description="von Mises concentration of the local scatterers' angles around the emitter-to-UAV "
        "azimuth (0: uniform) [-].",
    )

    # --- DFS estimation -----------------------------------------------------------
    dfs_method: Literal["cue", "power", "line", "dispersed"] = Field(
        "cue",
        description="Spectral analysis per interval: `cue`: line estimator when the propagation cue is LOS or "
        "OLOS, dispersed-spectrum estimator when NLOS; `power`: line estimator when the detected power is at "
        "least `line_power_threshold_dbm`; `line` / `dispersed`: always that one.",
    )
    line_power_threshold_dbm: float = Field(
        -90.0, description="Detected power from which `dfs_method: power` uses the line estimator [dBm]."
    )
    line_window: WindowName = Field(
        "boxcar", description="Window of the line (clean carrier) estimator; `boxcar` gives the ML estimate."
    )
    line_interpolation: Literal["newton", "quadratic", "jacobsen"] = Field(
        "newton",
        description="Peak refinement of the line estimator: `newton` iterates to the periodogram maximum "
        "(ML for one tone); `quadratic` interpolates log-magnitudes; `jacobsen` uses the complex DFT bins.",
    )
    line_dechirp: bool = Field(
        True,
        description="Line estimator: remove the linear frequency sweep seen between the two half intervals "
        "(UAV turns, close passes) before the final fit.",
    )
    zero_padding: int = Field(2, ge=1, description="FFT length over the interval length of the line estimator [-].")
    line_noise_band_hz: float = Field(
        25.0,
        gt=0,
        description="Half-width of the band around the line where the line estimator measures the noise density "
        "of the residual, for the SNR of its CRB standard deviation [Hz].",
    )
    dispersed_window: WindowName = Field("hann", description="Window of the dispersed-spectrum estimator.")
    dispersed_estimator: Literal["centroid", "peak"] = Field(
        "centroid",
        description="DFS of a dispersed spectrum: `centroid` (power-weighted mean frequency) or `peak` "
        "(maximum of the smoothed spectrum).",
    )
    smoothing_hz: float = Field(
        5.0, gt=0, description="Width of the moving average that smooths the dispersed Doppler spectrum [Hz]."
    )
    dispersed_threshold_db: float = Field(
        20.0,
        gt=0,
        description="Bins of the smoothed spectrum more than this below its maximum (noise floor removed) are "
        "left out of the centroid and the spread [dB].",
    )

    # --- detection and propagation cue --------------------------------------------
    detection_threshold_db: float = Field(
        3.0,
        gt=0,
        description="Energy detection: the emitter counts as received when the channel power exceeds the "
        "receiver noise power by this much; otherwise the cue is NLOS and the dispersed estimator is used [dB].",
    )
    cue_k_factor: Literal["min", "envelope"] = Field(
        "min",
        description="K-factor the cue reads: `envelope`, the moment estimate from |x|^2; `min`, the smaller of "
        "that and the spectral one (strongest line's power over the rest).",
    )
    cue_los_k_factor_db: float = Field(
        6.0, description="Cue LOS when the estimated Rician K-factor of the interval is at least this [dB]."
    )
    cue_nlos_k_factor_db: float = Field(
        0.0,
        description="Cue NLOS when the estimated K-factor is below this [dB]; between the two thresholds: OLOS.",
    )

    @model_validator(mode="after")
    def _consistent(self) -> SignalSpec:
        if self.cue_nlos_k_factor_db > self.cue_los_k_factor_db:
            raise ValueError("`cue_nlos_k_factor_db` must not exceed `cue_los_k_factor_db`")
        return self
