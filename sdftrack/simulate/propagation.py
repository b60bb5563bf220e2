"""True propagation state (LOS/OLOS/NLOS) per UAV per epoch, from a schedule or a random process."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sdftrack.scenario.schema import UAV, MarkovPropagation
from sdftrack.types import Propagation


def scheduled_states(uav: UAV, time_s: NDArray[np.float64]) -> NDArray[np.int64]:
    """States from the UAV's schedule: each entry holds up to its ``until_s``, the last to the end."""
    entries = uav.schedule or []
    until = np.array([e.until_s for e in entries])
    states = np.array([Propagation[e.state] for e in entries], dtype=np.int64)
    index = np.minimum(np.searchsorted(until, time_s, side="left"), len(entries) - 1)
    return states[index]


def markov_states(spec: MarkovPropagation, time_s: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.int64]:
    """Alternating LOS/NLOS stretches of exponential length; a share of LOS stretches are OLOS."""
    states = np.empty(len(time_s), dtype=np.int64)
    if len(time_s) == 0:
        return states
    in_nlos = spec.start_state == "NLOS"
    los_kind = Propagation.OLOS if spec.start_state == "OLOS" else Propagation.LOS
    t = float(time_s[0]) - 1e-9
    stretch_end = t + rng.exponential(spec.mean_nlos_s if in_nlos else spec.mean_los_s)
    for i, now in enumerate(time_s):
        while now > stretch_end:
            in_nlos = not in_nlos
            if not in_nlos:
                los_kind = Propagation.OLOS if rng.random() < spec.olos_share else Propagation.LOS
            stretch_end += rng.exponential(spec.mean_nlos_s if in_nlos else spec.mean_los_s)
        states[i] = Propagation.NLOS if in_nlos else los_kind
    return states
