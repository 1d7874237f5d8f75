"""scanservo: model-based ICP, a 2D laser line scanner model, the KUKA LBR iiwa 14 and the
closed-loop simulation of the scanservo project, at Rust speed with numpy in and out.

    >>> import scanservo
    >>> mesh = scanservo.Mesh.workpiece(triangles=20_000)
    >>> robot = scanservo.Robot.iiwa14()
    >>> result = scanservo.simulate(preset="no-estimation")
    >>> result.summary["max_total_error_mm"]
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Union

import numpy as np

from . import _native
from ._native import (
    ICP_STATUSES,
    PRESETS,
    IcpTarget,
    LineScanner,
    Mesh,
    Registration,
    Robot,
    __version__,
    beam_study,
    default_config,
    estimator_study,
    icp_defaults,
    icp_study,
    sensor_poses,
)

__all__ = [
    "Mesh",
    "LineScanner",
    "IcpTarget",
    "Registration",
    "Robot",
    "default_config",
    "icp_defaults",
    "simulate",
    "icp_study",
    "beam_study",
    "estimator_study",
    "sensor_poses",
    "SimResult",
    "SimulationError",
    "PRESETS",
    "ICP_STATUSES",
    "__version__",
]


def _plain(value: Any, key: str) -> Any:
    """Config values as the plain Python types the Rust side reads: numpy scalars and arrays
    become floats, ints and lists; anything else that is not a bool, number, string, list or
    dict is a TypeError naming its key."""
    if isinstance(value, dict):
        return {k: _plain(v, f"{key}.{k}" if key else str(k)) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), key)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{key}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"config `{key}`: {type(value).__name__} {value!r} is not a bool, number, string, list or dict")


@dataclass
class SimResult:
    """A run: `time` and one array per metric (mm / deg), `torques` and `q` (N, joints),
    `icp` (one dict per ICP run), `summary` (the CLI's summary.json) and, for the
    calibrating estimator, `calibration` (the CLI's calibration.json: write it with
    `json.dump` and pass its path as `{"estimator": {"start_from": path}}` to start a later
    run from what this one learnt)."""

    summary: Dict[str, Any]
    time: np.ndarray
    model_error_mm: np.ndarray
    model_error_deg: np.ndarray
    pose_estimation_error_mm: np.ndarray
    pose_estimation_error_deg: np.ndarray
    control_error_mm: np.ndarray
    control_error_deg: np.ndarray
    total_error_mm: np.ndarray
    total_error_deg: np.ndarray
    path_speed_mm_s: np.ndarray
    desired_speed_mm_s: np.ndarray
    torques: np.ndarray
    q: np.ndarray
    icp: List[Dict[str, Any]] = field(default_factory=list)
    calibration: Optional[Dict[str, Any]] = None


def simulate(
    config: Optional[Dict[str, Any]] = None,
    preset: str = "estimation",
    mcap: Optional[Union[str, "os.PathLike[str]"]] = None,
) -> SimResult:
    """Runs the closed loop (the CLI's `scanservo run`).

    `config` holds keys on top of the preset, nested as in `default_config()` (numpy values
    are fine); an unknown key or a bad value raises ValueError naming it. `mcap` is a path
    for the Foxglove recording. Ctrl-C interrupts with KeyboardInterrupt; a run that stops
    early raises `SimulationError`, whose `result` holds what ran."""
    if config is not None and not isinstance(config, dict):
        raise TypeError("`config` must be a dict (see scanservo.default_config())")
    plain = _plain(config, "") if config else None
    summary, series, icp, error, calibration = _native.simulate_native(
        plain, preset, None if mcap is None else os.fspath(mcap)
    )
    result = SimResult(summary=summary, icp=icp, calibration=calibration, **series)
    if error is not None:
        raise SimulationError(error, result)
    return result


class SimulationError(RuntimeError):
    """A run that stopped early: a failing part, a non-finite state, a joint leaving its
    range or a diverging controller (the message says which and when). `result` is the
    `SimResult` of what ran up to then."""

    def __init__(self, message: str, result: SimResult) -> None:
        super().__init__(message)
        self.result = result
