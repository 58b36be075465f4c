"""Radar measurements of the simulated truth target, ready for the wire.

The truth and the noise come from :mod:`muav_core.world`, which is
counter-based: the measurement of receiver ``i`` at epoch ``k`` is the same
whatever process makes it, so the emulated fleet and ``muav simulate`` draw
identical noise. A receiver's epoch is a scan (:func:`muav_core.world.scan`: the
scenario's ``p_detect`` and clutter), sent as ``scan_size`` messages or one empty
scan. Each measurement carries the receiver's own position and
ground velocity at ``t_k`` (from ``S_k``), exactly.
"""

from __future__ import annotations

from typing import Any

from muav_core import vehicle, world
from muav_core.config import Scenario
from muav_core.mavlink import translate as tr
from muav_core.types import RadarMeasurement, VehicleState

Message = Any


class RadarSynth:
    """Synthesises every receiver's measurement of the truth target.

    Parameters
    ----------
    scenario : Scenario
        Radar, target and noise settings.
    seed : int
        Seed of the truth and the noise.
    duration_s : float, optional
        How long the truth must last (defaults to the scenario's duration).
    """

    def __init__(self, scenario: Scenario, seed: int, duration_s: float | None = None) -> None:
        self.scenario = scenario
        self.seed = seed
        steps = int(round((duration_s or scenario.duration_s) / scenario.dt_s))
        extra = max(2, steps - scenario.steps + 2)
        self.truth = world.make_truth(scenario, seed, extra_steps=extra)

    def measure(self, t_s: float, receiver_id: int, state: VehicleState) -> RadarMeasurement:
        """Receiver ``receiver_id``'s measurement at ``t_s`` from its state at ``t_s``."""
        wn, we = self.scenario.wind.vn_mps, self.scenario.wind.ve_mps
        vn, ve = vehicle.ground_velocity(state, wn, we)
        return world.synthesize(
            self.scenario, self.seed, self.truth, t_s, receiver_id,
            state.north_m, state.east_m, vn, ve,
        )  # fmt: skip

    def scan(
        self, t_s: float, receiver_id: int, state: VehicleState
    ) -> tuple[RadarMeasurement, list[RadarMeasurement]]:
        """Receiver ``receiver_id``'s scan at ``t_s`` (:func:`muav_core.world.scan`).

        Returns the scan's detections and a measurement of the receiver (its position,
        velocity and noise at ``t_s``, what an empty scan still tells).
        """
        wn, we = self.scenario.wind.vn_mps, self.scenario.wind.ve_mps
        vn, ve = vehicle.ground_velocity(state, wn, we)
        args = (self.scenario, self.seed, self.truth, t_s, receiver_id,
                state.north_m, state.east_m, vn, ve)  # fmt: skip
        dets = world.scan(*args)
        return (dets[0] if dets else world.synthesize(*args)), dets

    def messages(
        self, receiver: RadarMeasurement, scan: list[RadarMeasurement], alt_m: float,
        lockstep: bool = False,
    ) -> list[Message]:
        """``MUAV_RADAR_MEASUREMENT`` messages of a scan (receiver at height ``alt_m``)."""
        flags = (
            tr.RADAR_FLAG_SIMULATED
            | tr.RADAR_FLAG_RX_POSITION_VALID
            | tr.RADAR_FLAG_RX_VELOCITY_VALID
            | (tr.RADAR_FLAG_LOCKSTEP if lockstep else 0)
        )
        return tr.radar_scan_to_msgs(
            scan, receiver, self.scenario.radar.carrier_hz, self.scenario.base.origin,
            rx_down_m=-alt_m, rx_vd_mps=0.0, flags=flags,
        )  # fmt: skip

    def message(
        self, meas: RadarMeasurement, alt_m: float, lockstep: bool = False
    ) -> Message:
        """The ``MUAV_RADAR_MEASUREMENT`` of a scan of the one detection ``meas``."""
        return self.messages(meas, [meas], alt_m, lockstep)[0]
