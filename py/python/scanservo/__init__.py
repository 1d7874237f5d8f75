"""scanservo: model-based ICP, a 2D laser line scanner model, the KUKA LBR iiwa 14 and the
closed-loop simulation of the scanservo project, at Rust speed with numpy in and out.

    >>> import scanservo
    >>> mesh = scanservo.Mesh.workpiece(triangles=20_000)
    >>> robot = scanservo.Robot.iiwa14()
    >>> result = scanservo.simulate(preset="no-estimation")
    >>> result.summary["max_total_error_mm"]
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import numpy as np

from ._native import IcpTarget, LineScanner, Mesh, Registration, Robot
from . import _native

__all__ = ["Mesh", "LineScanner", "IcpTarget", "Registration", "Robot", "default_config", "simulate", "icp_study", "beam_study", "sensor_poses", "SimResult", "PRESETS"]

PRESETS = ("estimation", "no-estimation", "pd", "ideal", "noise-only", "model-error-only")


def _toml_loads(text: str) -> Dict[str, Any]:
    try:
        import tomllib  # Python >= 3.11
    except ImportError:  # pragma: no cover
        import tomli as tomllib  # type: ignore
    return tomllib.loads(text)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if f != f:
            return "nan"
        if f in (float("inf"), float("-inf")):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"config value {v!r} of type {type(v).__name__} cannot be written as TOML")


def _toml_dumps(d: Dict[str, Any], prefix: str = "") -> str:
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in d.items():
        if isinstance(v, dict):
            name = f"{prefix}{k}"
            out += f"\n[{name}]\n" + _toml_dumps(v, name + ".")
    return out


def default_config(preset: str = "estimation") -> Dict[str, Any]:
    """The full scenario of a preset as a nested dict (the CLI's `scanservo config`)."""
    return _toml_loads(_native.default_config_toml(preset))


@dataclass
class SimResult:
    """A run: `time` and one array per metric (mm / deg), `torques` (N, 7), `q` (N, 7),
    `icp` (one dict per ICP run) and `summary` (the CLI's summary.json)."""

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


def simulate(config: Optional[Dict[str, Any]] = None, preset: str = "estimation", mcap: Optional[str] = None) -> SimResult:
    """Runs the closed loop. `config` holds keys on top of the preset (as `default_config`);
    `mcap` a path for the Foxglove recording. Ctrl-C interrupts with KeyboardInterrupt."""
    if config is not None and not isinstance(config, dict):
        raise TypeError("`config` must be a dict (see scanservo.default_config())")
    text = _toml_dumps(config) if config else None
    summary_json, series, icp = _native.simulate_native(text, preset, None if mcap is None else str(mcap))
    return SimResult(summary=json.loads(summary_json), icp=icp, **series)


def sensor_poses(count: int = 10) -> np.ndarray:
    """The sensor poses of the thesis's §3.4 study as `pose_sensor_object` matrices (O in S),
    shape (count, 4, 4): for `LineScanner.scan` and ICP experiments of your own."""
    return _native.sensor_poses(count)


def icp_study() -> Dict[str, Any]:
    """Thesis §3.4 (Tables 3.4 and 3.5): the CLI's icp_study.json as a dict."""
    return json.loads(_native.icp_study_json())


def beam_study(preset: str = "estimation") -> List[Dict[str, Any]]:
    """Thesis §5.6 / Table 5.2: the closed loop with 640, 320, 160 and 80 beams; one dict per
    row (the CLI's beam_study.json)."""
    return json.loads(_native.beam_study_json(preset))
