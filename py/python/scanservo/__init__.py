"""scanservo: model-based ICP, a 2D laser line scanner model, the KUKA LBR iiwa 14 and the
closed-loop simulation of the scanservo project, at Rust speed with numpy in and out.

    >>> import scanservo
    >>> mesh = scanservo.Mesh.workpiece(triangles=20_000)
    >>> robot = scanservo.Robot.iiwa14()
    >>> result = scanservo.simulate(preset="no-estimation")
    >>> result.summary["max_total_error_mm"]
    >>> table = scanservo.sweep("examples/sweep.toml")   # a pandas DataFrame, a row per run
    >>> estimates = scanservo.replay("out/run/bag")        # a recorded ROS 2 bag, replayed
"""

from __future__ import annotations

import concurrent.futures
import importlib
import multiprocessing
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Union

import numpy as np

from . import _native
from ._native import (
    CalibratingEstimator,
    Estimator,
    FilteringEstimator,
    ICP_STATUSES,
    MACHINE_DEPENDENT,
    ELLIPSOID_MAGNIFICATION,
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
    "Estimator",
    "CalibratingEstimator",
    "FilteringEstimator",
    "replay",
    "default_config",
    "icp_defaults",
    "simulate",
    "icp_study",
    "beam_study",
    "estimator_study",
    "sensor_poses",
    "sweep",
    "sweep_run",
    "RayExecutor",
    "MACHINE_DEPENDENT",
    "ELLIPSOID_MAGNIFICATION",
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


@dataclass(repr=False)
class SimResult:
    """A run. The series are sampled every `loop.record_every` controller periods (10 ms by
    default) from t = 0, a row per sample: `time` (s) and one array per error (mm / deg,
    §5.1.3: `model_error_*` K̃ vs K, `pose_estimation_error_*` K̃ vs K̂, `control_error_*`
    K̂ vs T, `total_error_*` K̃ vs T), `path_speed_mm_s`, `desired_speed_mm_s`,
    `contact_o_mm` (N, 3: the desired contact point on the workpiece, in O, mm;
    `course.png` draws it), the contact frames in W as (N, 7) rows x, y, z (m), qx, qy,
    qz, qw: `contact_real_w` (K̃), `contact_estimated_w` (K̂; K without estimation),
    `contact_nominal_w` (K), the errors as (N, 6) rows of translation (mm) and rotation
    vector (deg): `total_error_6d` (K̃ in the tool frame T, in T's axes) and
    `pose_estimation_error_6d` (K̃ in K̂), whose norms are the `*_mm` and `*_deg` series;
    `torques` and `q` (N, joints). `summary` (the CLI's summary.json) takes its maxima
    and RMS over t >= `trajectory.t_init` at every controller period, so a series'
    maximum over all its samples can be larger (the approach before T_init) or slightly
    smaller (between samples). `icp` holds one dict per ICP run (`icp_table()`: a
    DataFrame). For the calibrating estimator, `calibration` is the CLI's calibration.json:
    write it with `json.dump` and pass its path as `{"estimator": {"start_from": path}}`
    to start a later run from what this one learnt."""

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
    contact_o_mm: np.ndarray
    contact_real_w: np.ndarray
    contact_estimated_w: np.ndarray
    contact_nominal_w: np.ndarray
    total_error_6d: np.ndarray
    pose_estimation_error_6d: np.ndarray
    torques: np.ndarray
    q: np.ndarray
    icp: List[Dict[str, Any]] = field(default_factory=list)
    calibration: Optional[Dict[str, Any]] = None

    def icp_table(self):
        """`icp` as a pandas DataFrame, a row per registration: `time_s` (s), `points`,
        `iterations`, `rms_m` (m), `status`, `latency_us` (µs, measured), `accepted`,
        `event`, `mode`, `cost_us` (µs, modelled) and the counted work as `work.exact`,
        `work.centroid`, ... (docs/performance.md)."""
        pd = _optional("pandas", "SimResult.icp_table returns a pandas DataFrame", "sweep")
        return pd.json_normalize(self.icp) if self.icp else pd.DataFrame()

    def __repr__(self) -> str:
        # A few lines: a notebook cell that ends in a result must not print 28,715 dicts.
        s = self.summary
        n = len(self.time)
        step = f", every {1e3 * (self.time[1] - self.time[0]):.0f} ms" if n > 1 else ""
        lines = [
            f"SimResult(preset {s.get('preset')!r}, seed {s.get('seed')}, "
            f"{s.get('sim_time_s', 0.0):.2f} s simulated, {s.get('icp_runs', 0)} ICP runs",
            f"  max total error {s.get('max_total_error_mm', float('nan')):.4f} mm / "
            f"{s.get('max_total_error_deg', float('nan')):.4f} deg (summary: from T_init, "
            f"every controller period); estimation "
            f"{s.get('max_pose_estimation_error_mm', float('nan')):.4f} mm, control "
            f"{s.get('max_control_error_mm', float('nan')):.4f} mm, model "
            f"{s.get('max_model_error_mm', float('nan')):.3f} mm",
            f"  {n} samples{step} from t = 0: time, model/pose_estimation/control/total"
            f"_error_mm and _deg, total/pose_estimation_error_6d, contact_real/estimated/nominal_w,"
            f" path_speed_mm_s, desired_speed_mm_s, contact_o_mm, torques, q",
            f"  icp: {len(self.icp)} dicts (icp_table(): a DataFrame); summary"
            + (", calibration)" if self.calibration is not None else ")"),
        ]
        return "\n".join(lines)


def simulate(
    config: Optional[Dict[str, Any]] = None,
    preset: str = "estimation",
    mcap: Optional[Union[str, "os.PathLike[str]"]] = None,
    live: bool = False,
    speed: float = 1.0,
    port: int = 8765,
    host: str = "127.0.0.1",
    ros2_bag: Optional[Union[str, "os.PathLike[str]"]] = None,
    joint_state_rate: float = 1000.0,
    ros2_float64: bool = False,
) -> SimResult:
    """Runs the closed loop (the CLI's `scanservo run`).

    `config` holds keys on top of the preset, nested as in `default_config()` (numpy values
    are fine); an unknown key or a bad value raises ValueError naming it. `mcap` is a path
    for the Foxglove recording. `live=True` serves the run to the Foxglove app while it
    runs (Foxglove WebSocket on `host:port`, docs/foxglove.md), paced to `speed` times
    real time. `ros2_bag` is a new folder for the run as a ROS 2 bag (rosbag2, MCAP;
    docs/ros2.md), with joint states at `joint_state_rate` per second and the profiles'
    points as float32 (a scanner driver's) or, with `ros2_float64`, float64. Ctrl-C interrupts
    with KeyboardInterrupt; a run that stops early raises `SimulationError`, whose `result`
    holds what ran."""
    if config is not None and not isinstance(config, dict):
        raise TypeError("`config` must be a dict (see scanservo.default_config())")
    if not live and (speed != 1.0 or port != 8765 or host != "127.0.0.1"):
        raise ValueError("`speed`, `port` and `host` are for the live view: pass live=True")
    if live and not 0 <= int(port) <= 65535:
        raise ValueError(f"`port`: {port} is not a TCP port (0 to 65535; 0: any free port)")
    plain = _plain(config, "") if config else None
    summary, series, icp, error, calibration = _native.simulate_native(
        plain,
        preset,
        None if mcap is None else os.fspath(mcap),
        (str(host), int(port), float(speed)) if live else None,
        None if ros2_bag is None
        else (os.fspath(ros2_bag), float(joint_state_rate), bool(ros2_float64)),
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


SweepSpec = Union[str, "os.PathLike[str]", Dict[str, Any]]


def sweep_run(spec: SweepSpec, index: int) -> Dict[str, Any]:
    """Run `index` of a sweep (the CLI's `scanservo sweep`, docs/sweeps.md) and its row: a
    dict of column -> value in the CLI's column order (`index`, `sample`, the parameters,
    the summary's numbers with dotted names, `error`). `spec` is a spec file's path, its
    TOML text or a dict of the same keys. A run's scenario follows from (spec, index)
    alone, so this is the function to map over `range(runs)` on any executor; the workpiece
    is built once per process and shared by the runs there."""
    plain = _plain(spec, "") if isinstance(spec, dict) else _spec_arg(spec)
    return _native.sweep_run(plain, index)


def _spec_arg(spec: Any) -> Any:
    return os.fspath(spec) if isinstance(spec, os.PathLike) else spec


def _report(done: int, runs: int, started: float) -> None:
    elapsed = time.monotonic() - started
    left = elapsed / done * (runs - done)
    print(f"\rscanservo.sweep: {done}/{runs} runs, {elapsed:.0f} s elapsed, {left:.0f} s left   ",
          end="" if done < runs else "\n", file=sys.stderr, flush=True)


def sweep(
    spec: SweepSpec,
    executor: Optional[concurrent.futures.Executor] = None,
    progress: Union[bool, Callable[[int, int], None]] = True,
):
    """Runs every run of a sweep spec and returns a pandas DataFrame, a row per run in
    index order (the rows of the CLI's results.parquet; only the `MACHINE_DEPENDENT`
    columns, wall-clock times, differ between two sweeps of the same spec).

    `spec` is a spec file's path, its TOML text or a dict; every run's scenario is checked
    before any run starts (ValueError naming the run and the key). `executor` is any
    `concurrent.futures.Executor`: by default a process pool over the machine's cores; a
    Dask cluster's `distributed.Client(...).get_executor()`, or `RayExecutor()` for Ray.
    `progress`: a line on stderr (True), none (False), or a callable(done, runs)."""
    pd = _optional("pandas", "scanservo.sweep returns a pandas DataFrame", "sweep")
    plain = _plain(spec, "") if isinstance(spec, dict) else _spec_arg(spec)
    text, runs, _ = _native.sweep_prepare(plain)
    own = executor is None
    if own:
        # Fresh interpreters: forking a process whose Rust thread pools already run is unsafe.
        executor = concurrent.futures.ProcessPoolExecutor(
            max_workers=os.cpu_count() or 1, mp_context=multiprocessing.get_context("spawn")
        )
    report = progress if callable(progress) else (_report if progress else None)
    started = time.monotonic()
    rows: List[Optional[Dict[str, Any]]] = [None] * runs
    try:
        futures = {executor.submit(sweep_run, text, i): i for i in range(runs)}
        for done, future in enumerate(concurrent.futures.as_completed(futures), 1):
            rows[futures[future]] = future.result()
            if report is _report:
                _report(done, runs, started)
            elif report is not None:
                report(done, runs)
    finally:
        if own:
            executor.shutdown(cancel_futures=True)
    return pd.DataFrame.from_records(rows)


def replay(
    bag: Union[str, "os.PathLike[str]"],
    config: Optional[Union[Dict[str, Any], str, "os.PathLike[str]"]] = None,
    preset: str = "precision",
    profiles_topic: str = "/scancontrol_pointcloud",
    joints_topic: str = "/joint_states",
    truth_topic: str = "/sim/ground_truth/workpiece",
    sensor_frame: str = "scancontrol",
    compare_from: Optional[float] = None,
):
    """Runs an estimator on a recorded ROS 2 bag (the CLI's `scanservo replay`,
    docs/ros2.md) and returns a pandas DataFrame of its estimates, a row per registered
    profile: `t` (s, the stamp of the joint reading the estimate was given at), `x`, `y`,
    `z` (m) and `qx`, `qy`, `qz`, `qw` of the estimated workpiece pose in W.
    `df.attrs["summary"]` is `replay.json`'s dict (profiles read, registered, rejected,
    dropouts, first lock-on, events, the errors against the bag's ground truth where it
    has one), `df.attrs["calibration"]` the calibration a calibrating estimator learnt
    (`calibration.json`'s dict) or None.

    `bag` is a rosbag2 folder or a bare .mcap. `config` is the cell's scenario: a TOML
    file's path, or a dict of keys on top of `preset` (robot, poses.base, poses.sensor,
    workpiece, estimator, icp, scanner.beams). Topics as the CLI's flags; a profile whose
    `frame_id` is not `sensor_frame` is an error ("" accepts any); `compare_from` (s)
    compares with the ground truth from then on (default: the scenario's
    `trajectory.t_init`, as the summary of a run does).
    Ctrl-C interrupts with KeyboardInterrupt."""
    pd = _optional("pandas", "scanservo.replay returns a pandas DataFrame", "sweep")
    as_dict = isinstance(config, dict)
    summary, times, poses, calibration = _native.replay_native(
        os.fspath(bag),
        _plain(config, "") if as_dict else None,
        None if as_dict or config is None else os.fspath(config),
        preset,
        (profiles_topic, joints_topic, truth_topic, sensor_frame),
        compare_from,
    )
    df = pd.DataFrame(poses, columns=["x", "y", "z", "qx", "qy", "qz", "qw"])
    df.insert(0, "t", times)
    df.attrs["summary"] = summary
    df.attrs["calibration"] = calibration
    return df


def _optional(module: str, what: str, extra: str):
    """The optional dependency `module`; missing, an ImportError saying `what` needs it and
    the extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ImportError(
            f"{what}, which needs {module}: pip install 'scanservo[{extra}]' (or 'scanservo[all]')"
        ) from e


class RayExecutor(concurrent.futures.Executor):
    """A `concurrent.futures.Executor` over Ray tasks, for `sweep(spec, RayExecutor())`:
    each `submit` is one Ray task (`ray.init()` is called if Ray is not running yet;
    `num_cpus` per task, default 1)."""

    def __init__(self, num_cpus: float = 1.0) -> None:
        ray = _optional("ray", "RayExecutor runs on Ray", "cluster")

        if not ray.is_initialized():
            ray.init()
        self._ray = ray
        self._num_cpus = num_cpus
        self._remote: Dict[Callable[..., Any], Any] = {}

    def submit(self, fn, /, *args, **kwargs):
        """`fn(*args, **kwargs)` as a Ray task; a `concurrent.futures.Future` of its result."""
        remote = self._remote.get(fn)
        if remote is None:
            remote = self._ray.remote(num_cpus=self._num_cpus)(fn)
            self._remote[fn] = remote
        return remote.remote(*args, **kwargs).future()
