"""Scenario sources: what every ``--scenario`` accepts, resolved to a :class:`Scenario`.

``paper`` is the shipped preset, ``mc:SEED:RUN`` run RUN of ``muav montecarlo
--seed SEED``, anything else a path to a TOML file (:func:`muav_core.config.from_toml`).

The Monte Carlo study's scenario generator (:func:`random_scenario`) lives here,
between :mod:`muav_core.config` and the study (:mod:`muav_core.experiments.montecarlo`),
so that resolving ``mc:SEED:RUN`` imports neither the study nor the simulation, and
the configuration module imports nothing above it.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from muav_core.config import (
    ConfigError,
    Scenario,
    Target,
    VehicleInit,
    from_toml,
    paper_scenario,
)

SCENARIO_HELP = "'paper', 'mc:SEED:RUN' (a Monte Carlo run) or a scenario TOML file"
"""``--scenario`` help of every command: what :func:`load_scenario` accepts."""
MC_SPEC_PREFIX = "mc:"
MC_SPEC_DURATION_S = 300.0  # the default run length of ``muav montecarlo``

# The study's geometry (module docstring of muav_core.experiments.montecarlo).
MC_AREA_M = 1000.0
MC_TARGET_SPEED_MPS = 20.0
MC_N_UAV = 2


def random_scenario(
    master_seed: int,
    index: int,
    duration_s: float,
    *,
    area_m: float = MC_AREA_M,
    target_speed_mps: float = MC_TARGET_SPEED_MPS,
    n_uav: int = MC_N_UAV,
    brute_grid_deg: float = 1.0,
    filter_iterations: int = 1,
    base: Scenario | None = None,
) -> tuple[Scenario, dict[str, Any]]:
    """Run ``index`` of master seed ``master_seed`` of the Monte Carlo study.

    The target and every aircraft start uniformly in ``[0, area_m]^2`` (north,
    east), every heading uniform in ``[0, 360)`` degrees, the target at
    ``target_speed_mps``; everything else is ``base`` (default: the paper preset)
    with the innovation gate and the track-integrity test off: the study measures the
    planners with the paper's filter alone. Geometry and simulation seed are drawn from
    ``numpy.random.default_rng([master_seed, index])`` only.

    Parameters
    ----------
    master_seed, index : int
        The sweep's seed and the run's number in it.
    duration_s : float
        Length of the run [s].
    area_m, target_speed_mps, n_uav
        Side of the start square [m], target speed [m/s] and team size.
    brute_grid_deg : float
        ``planner.grid_step_deg`` of the brute-force reference [deg].
    filter_iterations : int
        ``filter.iterations`` (1: the paper's EKF).
    base : Scenario, optional
        The scenario whose other settings the run takes.

    Returns
    -------
    scenario : Scenario
    geometry : dict
        ``sim_seed``, target position and course, aircraft positions and
        headings, and the initial smallest aircraft separation.
    """
    b = paper_scenario() if base is None else base
    rng = np.random.default_rng([master_seed, index])
    tgt = rng.uniform(0.0, area_m, 2)
    course = rng.uniform(0.0, 2.0 * math.pi)
    uav = rng.uniform(0.0, area_m, (n_uav, 2))
    hdg = rng.uniform(0.0, 360.0, n_uav)
    sim_seed = int(rng.integers(0, 2**31 - 1))
    template = b.vehicles[0]
    vehicles = tuple(
        VehicleInit(
            north_m=float(uav[i, 0]),
            east_m=float(uav[i, 1]),
            heading_deg=float(hdg[i]),
            speed_mps=template.speed_mps,
            alpha_psi=template.alpha_psi,
            alt_m=template.alt_m,
        )
        for i in range(n_uav)
    )
    v = target_speed_mps
    target = Target(
        north_m=float(tgt[0]),
        east_m=float(tgt[1]),
        vn_mps=v * math.cos(course),
        ve_mps=v * math.sin(course),
    )
    scenario = b.replace(
        filter=dataclasses.replace(b.filter, gate_probability=1.0, iterations=filter_iterations),
        track=dataclasses.replace(b.track, integrity=False),
        planner=dataclasses.replace(b.planner, grid_step_deg=brute_grid_deg),
        name=f"mc-{master_seed}-{index}",
        duration_s=duration_s,
        seed=sim_seed,
        target=target,
        vehicles=vehicles,
    )
    d = np.sqrt(((uav[:, None, :] - uav[None, :, :]) ** 2).sum(axis=-1))
    geometry: dict[str, Any] = {
        "sim_seed": sim_seed,
        "target_north_m": float(tgt[0]),
        "target_east_m": float(tgt[1]),
        "target_course_deg": math.degrees(course),
    }
    for i in range(n_uav):
        geometry[f"uav{i + 1}_north_m"] = float(uav[i, 0])
        geometry[f"uav{i + 1}_east_m"] = float(uav[i, 1])
        geometry[f"uav{i + 1}_heading_deg"] = float(hdg[i])
    geometry["init_sep_m"] = float(d[np.triu_indices(n_uav, 1)].min())
    return scenario, geometry


def is_named_scenario(spec: str) -> bool:
    """Whether ``spec`` names a built-in scenario (not a file path)."""
    return spec == "paper" or spec.startswith(MC_SPEC_PREFIX)


def load_scenario(spec: str) -> Scenario:
    """``"paper"``, ``"mc:SEED:RUN"`` or a path to a TOML file.

    ``mc:SEED:RUN`` is run ``RUN`` of ``muav montecarlo --seed SEED``,
    :data:`MC_SPEC_DURATION_S` long (:func:`random_scenario`), so any run of a
    sweep can be flown and inspected alone.

    Raises
    ------
    ConfigError
        A malformed name or file, in one line naming the key or the file.
    """
    if spec == "paper":
        return paper_scenario()
    if spec.startswith(MC_SPEC_PREFIX):
        parts = spec[len(MC_SPEC_PREFIX) :].split(":")
        if len(parts) != 2 or not all(p.isascii() and p.isdigit() for p in parts):
            raise ConfigError(f"scenario {spec!r}: expected mc:SEED:RUN, non-negative integers")
        return random_scenario(int(parts[0]), int(parts[1]), MC_SPEC_DURATION_S)[0]
    if not Path(spec).exists():  # a misspelt name as much as a missing file
        raise ConfigError(f"{spec}: no such scenario file (--scenario takes {SCENARIO_HELP})")
    return from_toml(spec)
