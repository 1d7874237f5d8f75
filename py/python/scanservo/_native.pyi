"""Type stubs of the native module `scanservo._native` (Rust, pyo3). Units are SI (m, rad,
s) unless a name says otherwise; poses are 4x4 homogeneous matrices, `pose_a_b` = pose of
frame B in frame A."""

import os
from typing import Any, Dict, List, Literal, Optional, Tuple, TypedDict, Union

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
PathLike = Union[str, "os.PathLike[str]"]
Array = npt.NDArray[np.float64]

Tessellation = Literal["geodesic", "cube_sphere"]
Variant = Literal[
    "approx_point_to_plane", "exact_point_to_plane", "exact_point_to_point", "refined_point_to_plane", "projective_point_to_plane"
]
Status = Literal["converged", "max_iterations", "rejected_translation", "rejected_rotation", "too_few_points", "degenerate"]
Preset = Literal[
    "estimation", "no-estimation", "pd", "ideal", "noise-only", "model-error-only", "precision",
    "realistic",
]

# Counts, indices and seeds (`seed`, `count`, `triangles`, `frame`, ...) are whole numbers
# >= 0, a Python int or a numpy integer: a float is a TypeError, a negative number a
# ValueError, each naming the argument.

__version__: str
"""The version of the Rust crates this module was built from."""
PRESETS: List[str]
"""The presets of the thesis's chapter 5, for `simulate` and `default_config`."""
ICP_STATUSES: List[str]
"""Every value `Registration.status` can take."""

class RobustKernel(TypedDict, total=False):
    """Down-weighting of large residuals: `{"kind": "none"}`, `{"kind": "huber", "k": m}`,
    `{"kind": "tukey", "c": m}` or `{"kind": "adaptive_tukey", "factor": f, "min": m}` (c =
    max(min, factor · 1.4826 · median |r|) each iteration). `register(robust=...)` also
    takes a kind's name alone, with its usual threshold at the scanner's σ = 65 µm: "huber"
    k = 1.345σ, "tukey" c = 4.685σ, "adaptive_tukey" factor 4.685, min 50 µm."""

    kind: Literal["none", "huber", "tukey", "adaptive_tukey"]
    k: float
    c: float
    factor: float
    min: float

class Mesh:
    """A validated triangle mesh (m). Non-finite vertices, out-of-range indices and empty
    meshes raise ValueError; zero-area faces are dropped and an inward mesh is flipped.
    Picklable (its vertices and faces)."""

    def __init__(self, vertices: ArrayLike, faces: ArrayLike) -> None:
        """`vertices` (N, 3) floats, `faces` (M, 3) vertex indices."""
    @staticmethod
    def load(path: PathLike, scale: float = 1.0) -> "Mesh":
        """Loads binary or ASCII STL, OBJ or PLY, coordinates multiplied by `scale` (1e-3 for
        a part in mm). A missing file raises OSError, a malformed one ValueError."""
    @staticmethod
    def workpiece(triangles: int = 100_000, tessellation: Tessellation = "geodesic") -> "Mesh":
        """The generated default workpiece (252 x 230 x 112 mm, no symmetry), with about
        `triangles` triangles: near-equilateral ("geodesic") or quads split into right
        triangles ("cube_sphere", the closed-loop scenario's)."""
    @property
    def vertices(self) -> Array:
        """(N, 3) vertex positions."""
    @property
    def faces(self) -> npt.NDArray[np.int64]:
        """(M, 3) vertex indices, counter-clockwise seen from outside (Rust `triangles`)."""
    @property
    def normals(self) -> Array:
        """(M, 3) outward unit normals (2.13)."""
    @property
    def centroids(self) -> Array:
        """(M, 3) face centroids (2.14)."""
    def surface_area(self) -> float:
        """Surface area (m²)."""
    def is_closed(self) -> bool:
        """True when closed and consistently oriented."""
    def save_stl(self, path: PathLike, scale: float = 1.0) -> None:
        """Writes binary STL atomically, coordinates multiplied by `scale`."""
    def __len__(self) -> int:
        """Number of triangles."""

class LineScanner:
    """The 2D laser line scanner of Table 2.2: a fan of `beams` beams in the sensor's x-y
    plane, centred on +y, measuring between `l_min` and `l_max` with Gaussian noise.
    Picklable (its parameters)."""

    def __init__(
        self,
        *,
        opening_angle_deg: float = ...,
        beams: int = ...,
        l_min: float = ...,
        l_max: float = ...,
        period: float = ...,
        noise_sigma: float = ...,
        noise_mean: float = ...,
    ) -> None:
        """The fields of the Rust `ScannerParams` by keyword (angle in deg, lengths in m),
        each defaulting to Table 2.2: 21.4 deg, 640 beams, 0.19-0.29 m, 0.3 ms, σ = 65 µm."""
    @property
    def params(self) -> Dict[str, Any]:
        """The parameters in use."""
    def scan(
        self, mesh: Mesh, pose_sensor_object: ArrayLike, seed: Optional[int] = None
    ) -> Tuple[Array, npt.NDArray[np.int64]]:
        """(points (N, 3) in the sensor frame S, beam indices (N,)) of the beams that hit
        `mesh` placed at `pose_sensor_object` (O in S). `seed` (a whole number from 0 to
        2**64 - 1) seeds the noise; None: noise-free."""

class Registration:
    """The result of `IcpTarget.register` (Rust `icp::Registration`). Picklable."""

    transform: Array
    """H_icp (4x4): maps the points onto the model (3.6). The initial guess unless the status
    is "converged" or "max_iterations"."""
    iterations: int
    """Iterations run."""
    status: Status
    """How it ended: one of `ICP_STATUSES` (Rust `Status::name`)."""
    rms: float
    """RMS point-to-plane residual (m) at the end."""
    num_correspondences: int
    """Point-to-plane pairs in the last iteration."""
    eigenvalues: Array
    """The 6 eigenvalues of the scaled normal matrix, ascending."""
    degenerate: bool
    """The status is "degenerate": a direction the profile leaves unconstrained."""
    weak_directions: List[str]
    """The weakly constrained directions, e.g. "rotation about x (...)"."""
    points_dropped: int
    """Rows of `points` left out for a NaN or infinite coordinate (`drop_nonfinite`)."""

class IcpTarget:
    """A mesh prepared for model-based ICP (Rust `icp::Target`: a kd-tree over the centroids on top of the
    Mesh's normals and 1-rings). Made from a `Mesh`, it shares that mesh with the scanner: one BVH (built on
    the first scan or exact registration) serves both. Picklable (its mesh, prepared again on
    loading)."""

    def __init__(self, mesh_or_vertices: Union[Mesh, ArrayLike], faces: Optional[ArrayLike] = None) -> None:
        """`IcpTarget(mesh)` or `IcpTarget(vertices (N, 3), faces (M, 3))`."""
    def register(
        self,
        points: ArrayLike,
        initial: Optional[ArrayLike] = None,
        sensor_origin: Optional[ArrayLike] = None,
        *,
        drop_nonfinite: bool = True,
        variant: Variant = ...,
        max_iterations: int = ...,
        min_step_translation: float = ...,
        min_step_rotation: float = ...,
        max_translation: float = ...,
        max_rotation: float = ...,
        max_correspondence_distance: float = ...,
        robust: Union[RobustKernel, Literal["none", "huber", "tukey", "adaptive_tukey"]] = ...,
        min_points: int = ...,
        weak_ratio: float = ...,
        degenerate_ratio: float = ...,
        damping: float = ...,
        prior: float = ...,
        parallel_min_points: int = ...,
    ) -> Registration:
        """Registers `points` (N, 3), given in the object's nominal frame, to the mesh,
        starting from `initial` (4x4, default identity). With `sensor_origin` (3,), where
        the scanner's beams start in the points' frame, each point's lever arm is taken
        where its beam meets the tangent plane (Rust `register_from`): noise along the beams
        then does not bias the rotation; `variant="projective_point_to_plane"` (which needs
        it) pairs each point with where its beam meets the model. Rows with a NaN or
        infinite coordinate (a scanner's missing beams) are left out and counted
        (`points_dropped`); `drop_nonfinite=False` makes one a ValueError. A registration
        that fails on points whose extent is far from the mesh's warns of a unit mismatch
        (UserWarning). A bad keyword is a ValueError naming it, what it takes and its
        default; an unknown one a TypeError listing every argument. The keywords are the
        fields of the Rust `IcpParams` with their names and units (angles in radians); each
        one left out keeps the Rust default, which `icp_defaults()` lists (thesis Table
        3.3). The scenario's ICP is `register(points, initial, **default_config()["icp"])`. Releases
        the GIL; each thread keeps its own workspace.

        Keywords (default):
        - `variant` ("approx_point_to_plane", ApPzE): correspondences and metric, one of
          `Variant`'s names (docs/icp.md).
        - `max_iterations` (6): k_max (3.20).
        - `min_step_translation` (1e-4 m), `min_step_rotation` (0.1 deg in rad): a step
          below both ends the iteration as converged (3.19).
        - `max_translation` (0.05 m), `max_rotation` (5 deg in rad): a total correction
          beyond either is rejected (3.21).
        - `max_correspondence_distance` (inf, m): pairs farther apart are dropped.
        - `robust` ("none"): down-weighting of large residuals, a `RobustKernel` dict or a
          kind's name.
        - `min_points` (6): fewer usable pairs give "too_few_points".
        - `weak_ratio` (1e-4): a direction whose eigenvalue over the largest is below this
          is reported in `weak_directions` (§5.5.1).
        - `degenerate_ratio` (1e-10): below it the registration stops as "degenerate".
        - `damping` (3): Levenberg-Marquardt-style damping `damping · (rms / L)² · tr(A)`
          of each step (L the points' spread); 0: the thesis's Gauss-Newton step.
        - `prior` (0): weight of a pull of the total correction toward `initial`, which
          keeps directions a profile barely constrains near the guess.
        - `parallel_min_points` (2048): correspondences searched with threads from this
          many points on (the same result either way)."""

class Robot:
    """A serial arm (Rust `Model`). Every method takes joint vectors of length `nq` and
    releases the GIL while it computes. Picklable (the URDF's text and each `with_*` since,
    built again on loading), so process pools, Dask and Ray workers can take one."""

    @staticmethod
    def iiwa14() -> "Robot":
        """The KUKA LBR iiwa 14 R820 of the thesis's Table 2.1."""
    @staticmethod
    def from_urdf(path: PathLike, base: str, tip: str) -> "Robot":
        """The serial chain from link `base` to link `tip` of a URDF file (fixed joints
        merged). A malformed file raises ValueError naming the element."""
    @staticmethod
    def from_urdf_str(text: str, base: str, tip: str) -> "Robot":
        """As `from_urdf`, from the URDF's text."""
    def with_kinematic_errors(self, d_y: ArrayLike, q_offset: ArrayLike) -> "Robot":
        """A copy with the thesis's model error (2.25): per joint an offset `d_y` (m) along
        y of the joint frame and a joint-angle offset `q_offset` (rad)."""
    def with_armature(self, armature: ArrayLike) -> "Robot":
        """A copy with the drives' rotor inertias reflected to the joints (kg m², one per
        joint, >= 0): on the mass matrix's diagonal and in the inverse dynamics."""
    @property
    def nq(self) -> int:
        """Number of joints."""
    def fk(self, q: ArrayLike) -> Array:
        """Flange pose (4x4) in the base."""
    def jacobian(self, q: ArrayLike) -> Array:
        """Geometric Jacobian of the flange (6 x nq, rows [linear; angular], base axes)."""
    def rnea(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> Array:
        """Inverse dynamics: the torques for accelerations `qdd` at (q, qd)."""
    def mass_matrix(self, q: ArrayLike) -> Array:
        """Joint-space mass matrix M(q) (nq x nq)."""
    def gravity(self, q: ArrayLike) -> Array:
        """Gravity torques g(q)."""
    def nonlinear_effects(self, q: ArrayLike, qd: ArrayLike) -> Array:
        """C(q, qd) qd + g(q)."""
    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> Array:
        """Joint accelerations for torques `tau` at (q, qd)."""
    def ik(self, pose: ArrayLike, q0: ArrayLike) -> Array:
        """Joint positions that put the flange at `pose` (4x4), from `q0` (damped least
        squares within the joint limits, null space toward q = 0). ValueError if it does not
        converge."""

class Estimator:
    """A pose estimator driven by hand from a cell's readings (Rust: an `Estimator` fed by
    `CellFeed`): `add_profile` for each profile, `tick` (or `correction`) for each
    controller period. Build one as `CalibratingEstimator` or `FilteringEstimator`."""

    def add_profile(
        self,
        t: float,
        points: ArrayLike,
        q: ArrayLike,
        tau: Optional[ArrayLike] = None,
        frame: Optional[int] = None,
    ) -> Dict[str, Any]:
        """Registers a profile captured at `t` (s, after the last profile's): `points`
        (N, 3) in the sensor frame S (m; a row that is not finite is a beam without a
        point), `q` the joint positions then (rad, m; length nq), `tau` the joint torques
        then (N m, N; zeros if None), `frame` the scanner's frame counter (default one more
        than the last; a gap is a dropout). In effect from the next `tick`. Returns the
        registration's record: `time_s`, `points`, `iterations`, `rms_m`, `status`,
        `accepted`, `event` (None or a dict with `kind`, e.g. "locked_on"), `mode`
        ("acquisition", "tracking", ...), `work`, `cost_us`, `latency_us`."""
    def tick(self, t: float, q: ArrayLike, tau: Optional[ArrayLike] = None) -> Dict[str, Any]:
        """One controller period at `t` (s, not before the last tick's) with the joint
        readings then. Returns `correction` (4x4, H̄_icp: maps the nominal object frame O
        onto the measured one, thesis (3.6)), `workpiece` (4x4, the estimated pose of O in
        W = `nominal` @ inv(`correction`)), `nominal` (4x4, O in W from the nominal
        kinematics of `q`), `covariance` (6x6 of the correction: translation m², then
        rotation rad²; None where the estimator has none)."""
    def correction(
        self, q: ArrayLike, t: Optional[float] = None, tau: Optional[ArrayLike] = None
    ) -> Array:
        """The correction H̄_icp (4x4) for the joint readings `q`: one `tick` at `t`
        (default: the time of the last profile or tick)."""
    @property
    def profiles(self) -> int:
        """Profiles given so far."""
    @property
    def accepted(self) -> int:
        """Of them, those whose registration the estimator used."""

class CalibratingEstimator(Estimator):
    """The calibrating estimator: learns the arm's kinematic error (and, with
    `compliance={"prior": ...}`, its joints' compliances) online from the profiles, and
    predicts the correction from the joint readings (docs/estimation.md)."""

    def __init__(
        self,
        robot: Robot,
        target: Union[IcpTarget, Mesh],
        sensor_pose: ArrayLike,
        base_pose: Optional[ArrayLike] = None,
        object_pose: Optional[ArrayLike] = None,
        preset: Preset = "precision",
        icp: Optional[Dict[str, Any]] = None,
        budget_us: Optional[float] = None,
        start: Optional[Dict[str, Any]] = None,
        **params: Any,
    ) -> None:
        """`robot`: the arm's nominal model; `target`: the workpiece (in its frame O, m),
        held at `object_pose` (O on the robot's tip; default identity); `sensor_pose`: the
        sensor frame S in the world W; `base_pose`: the robot base in W (default
        identity). A pose is a 4x4 matrix or `[x, y, z, qx, qy, qz, qw]` as a tf message
        has it (a unit quaternion is taken to the bit, e.g. from a bag's /tf_static). Every setting defaults to the scenario
        `preset`'s: `icp` (IcpParams fields, the tracking ICP), `budget_us` (µs of modelled
        compute per profile; None: the preset's, one scan period: 1,000), `start` (a
        `calibration()` dict of an earlier run), and `params`: sections of
        `[estimator.calibration]` as dicts (`prior`, `keyframes`, `solve`, `acquisition`,
        `tracking`, `output`, `compliance`), each key optional. An unknown key raises
        TypeError naming it, a bad value ValueError."""
    def calibration(self) -> Dict[str, Any]:
        """What it learnt, as `calibration.json` holds it (`start=` of a later one)."""
    def identified(self) -> Tuple[Array, Array]:
        """The identified error twists [ω; v] (rad, m), the base's first then one per joint
        (nq + 1, 6), and their standard deviations (nq + 1, 6)."""
    @property
    def locked_at(self) -> Optional[float]:
        """When the estimate first locked on (s), or None."""

class FilteringEstimator(Estimator):
    """The thesis's estimator: each profile registered from the last result (3.27)-(3.28),
    the pose filter of Table 3.2 (3.23)-(3.26) on the results."""

    def __init__(
        self,
        robot: Robot,
        target: Union[IcpTarget, Mesh],
        sensor_pose: ArrayLike,
        base_pose: Optional[ArrayLike] = None,
        object_pose: Optional[ArrayLike] = None,
        preset: Preset = "estimation",
        icp: Optional[Dict[str, Any]] = None,
        **params: Any,
    ) -> None:
        """Arguments as `CalibratingEstimator`'s; `params` are the pose filter's (`b0`
        1/s², `b1` 1/s, `dt` s: the period `tick` is called at), defaults the preset's."""

def replay_native(
    bag: PathLike,
    config: Optional[Dict[str, Any]] = None,
    config_path: Optional[PathLike] = None,
    preset: str = "precision",
    topics: Tuple[str, str, str, str] = ...,
    compare_from: Optional[float] = None,
) -> Tuple[Dict[str, Any], Array, Array, Optional[Dict[str, Any]]]:
    """An estimator on a recorded ROS 2 bag; use `scanservo.replay`."""

def default_config(preset: Preset = "estimation") -> Dict[str, Any]:
    """The full scenario of a preset as a nested dict (the CLI's `scanservo config`)."""

def icp_defaults() -> Dict[str, Any]:
    """The Rust defaults of `IcpTarget.register`'s keywords (thesis Table 3.3)."""

def sensor_poses(count: int = 10) -> npt.NDArray[np.float64]:
    """The sensor poses of the thesis's §3.4 study as `pose_sensor_object` (O in S), shape
    (count, 4, 4)."""

def icp_study() -> Dict[str, Any]:
    """Thesis §3.4 (Tables 3.4 and 3.5): the CLI's icp_study.json as a dict."""

def beam_study(preset: Preset = "estimation") -> List[Dict[str, Any]]:
    """Thesis §5.6 / Table 5.2: the closed loop with 640, 320, 160 and 80 beams, one dict per
    row (the CLI's beam_study.json)."""

def estimator_study(
    random_draws: int = 3, seed: int = 1, course_length: Optional[float] = None
) -> List[Dict[str, Any]]:
    """Every estimator (thesis, precision, precision with fused control) on the thesis's
    scenario, noise only, 5x speed, the geodesic mesh and `random_draws` scenarios with
    random model errors: one dict per run (the CLI's estimator_study.json), with
    `max_total_error_mm`, `lock_time_s`, `median_us_per_profile`, ... Runs in parallel."""

def simulate_native(
    config: Optional[Dict[str, Any]] = None,
    preset: str = "estimation",
    mcap: Optional[PathLike] = None,
    live: Optional[Tuple[str, int, float]] = None,
    ros2_bag: Optional[Tuple[PathLike, float, bool]] = None,
) -> Tuple[
    Dict[str, Any], Dict[str, np.ndarray], List[Dict[str, Any]], Optional[str], Optional[Dict[str, Any]]
]:
    """The closed loop; use `scanservo.simulate`."""

ELLIPSOID_MAGNIFICATION: float
"""How much larger than life the live/MCAP view draws the estimate's 3σ ellipsoid."""

MACHINE_DEPENDENT: List[str]
"""The sweep columns that measure the machine (wall-clock times), not the run."""

def sweep_prepare(spec: Union[str, Dict[str, Any]]) -> Tuple[str, int, List[str]]:
    """Parses and checks a sweep spec (path, TOML text or dict): (self-contained TOML, runs,
    each run's grid-cell label). ValueError naming the run and key of a bad spec."""

def sweep_run(spec: Union[str, Dict[str, Any]], index: int) -> Dict[str, Any]:
    """Runs run `index` of a sweep spec; its row (column -> value, in column order)."""
