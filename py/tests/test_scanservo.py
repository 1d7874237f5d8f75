"""The Python package against the Rust side on fixed cases, and its error handling."""

import ast
import json
import pathlib
import sys
import threading

import numpy as np
import pytest

import scanservo
from conftest import require_cli


def test_fk_at_zero_is_1332_mm_and_mass_matrix_is_spd():
    robot = scanservo.Robot.iiwa14()
    flange = robot.fk(np.zeros(7))
    assert flange.shape == (4, 4)
    assert abs(flange[2, 3] - 1.332) < 1e-12
    assert np.allclose(flange[:3, :3], np.eye(3), atol=1e-12)
    q = np.array([0.3, -0.5, 0.2, 1.0, -0.4, 0.7, 0.1])
    m = robot.mass_matrix(q)
    assert np.allclose(m, m.T, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(m) > 0)
    # RNEA = M qdd + nle, and forward dynamics inverts it.
    qd, qdd = np.linspace(-0.5, 0.5, 7), np.linspace(1.0, -1.0, 7)
    tau = robot.rnea(q, qd, qdd)
    assert np.allclose(tau, m @ qdd + robot.nonlinear_effects(q, qd), atol=1e-10)
    assert np.allclose(robot.forward_dynamics(q, qd, tau), qdd, atol=1e-9)
    assert robot.jacobian(q).shape == (6, 7)
    assert np.allclose(robot.nonlinear_effects(q, np.zeros(7)), robot.gravity(q), atol=1e-12)


def test_model_error_and_ik():
    robot = scanservo.Robot.iiwa14()
    real = robot.with_kinematic_errors(np.full(7, 0.002), np.radians([0, 0, 0, 0.5, 1, 1, 1]))
    d = np.linalg.norm(real.fk(np.zeros(7))[:3, 3] - robot.fk(np.zeros(7))[:3, 3])
    assert abs(d * 1e3 - 8.59) < 0.005
    q_true = np.array([0.2, 0.4, -0.3, -1.2, 0.5, 0.8, -0.2])
    q = robot.ik(robot.fk(q_true), q_true + 0.1)
    assert np.allclose(robot.fk(q), robot.fk(q_true), atol=1e-9)


def test_icp_recovers_a_known_transform_with_exact_and_refined_variants():
    mesh = scanservo.Mesh.workpiece(triangles=50_000)
    target = scanservo.IcpTarget(mesh)
    c, n = mesh.centroids, mesh.normals
    pts = c[(n[:, 2] > 0.3) & (np.abs(c[:, 0]) < 0.045) & (np.abs(c[:, 1]) < 0.04)][::3]
    a = np.radians(1.0)
    truth = np.eye(4)
    truth[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    truth[:3, 3] = [0.002, -0.001, 0.001]
    inv = np.linalg.inv(truth)
    src = pts @ inv[:3, :3].T + inv[:3, 3]
    for variant in ["exact_point_to_plane", "refined_point_to_plane"]:
        r = target.register(src, variant=variant, max_iterations=30, min_step_translation=1e-13, min_step_rotation=1e-14)
        assert r.status == "converged", r
        assert np.allclose(r.transform, truth, atol=1e-9)
    r = target.register(src)
    assert r.eigenvalues.shape == (6,) and not r.degenerate


def test_workpiece_tessellations():
    geo = scanservo.Mesh.workpiece(triangles=10_000)
    cube = scanservo.Mesh.workpiece(triangles=10_000, tessellation="cube_sphere")
    assert len(geo.faces) == 20 * 22 * 22 and len(cube.faces) == 12 * 29 * 29
    # Same surface: the same bounding box.
    assert np.allclose(geo.vertices.min(0), cube.vertices.min(0), atol=1e-12)
    assert np.allclose(geo.vertices.max(0), cube.vertices.max(0), atol=1e-12)
    with pytest.raises(ValueError, match="tessellation"):
        scanservo.Mesh.workpiece(tessellation="icosphere")


def test_scanner_sees_the_workpiece_and_is_reproducible():
    mesh = scanservo.Mesh.workpiece(triangles=20_000)
    scanner = scanservo.LineScanner()
    # Sensor 240 mm above the top, looking down (S's y = -z of O).
    pose_o_s = np.eye(4)
    pose_o_s[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    pose_o_s[:3, 3] = [0, 0, 0.112 + 0.24]
    pose_s_o = np.linalg.inv(pose_o_s)
    pts, beams = scanner.scan(mesh, pose_s_o)
    assert pts.shape[1] == 3 and len(pts) == len(beams) > 500
    assert np.all((np.linalg.norm(pts, axis=1) > 0.19) & (np.linalg.norm(pts, axis=1) < 0.29))
    a, _ = scanner.scan(mesh, pose_s_o, seed=3)
    b, _ = scanner.scan(mesh, pose_s_o, seed=3)
    assert np.array_equal(a, b) and not np.array_equal(a, pts)


def test_bad_input_raises_with_the_argument_named(tmp_path):
    robot = scanservo.Robot.iiwa14()
    with pytest.raises(ValueError, match="q"):
        robot.fk(np.zeros(6))
    with pytest.raises(ValueError, match="not finite"):
        robot.fk(np.array([0, 0, np.nan, 0, 0, 0, 0.0]))
    # Wrong dtypes are TypeErrors naming the argument; integers and bools convert.
    for wrong in [np.array(["a"] * 7), ["a"] * 7, np.zeros(7, dtype=complex), np.array([None] * 7, dtype=object), {"q": 1}]:
        with pytest.raises(TypeError, match="q"):
            robot.fk(wrong)
    assert np.array_equal(robot.fk(np.zeros(7, dtype=np.int32)), robot.fk(np.zeros(7)))
    with pytest.raises(TypeError, match="points"):
        scanservo.IcpTarget(np.eye(3), np.array([[0, 1, 2]])).register(np.full((10, 3), "x"))
    with pytest.raises(TypeError, match="faces"):
        scanservo.Mesh(np.eye(3), np.array([["0", "1", "2"]]))
    with pytest.raises(ValueError, match="vertices"):
        scanservo.Mesh(np.zeros((3, 2)), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="vertex 5"):
        scanservo.Mesh(np.eye(3), np.array([[0, 1, 5]]))
    with pytest.raises(OSError):
        scanservo.Mesh.load(str(tmp_path / "missing.stl"))
    target = scanservo.IcpTarget(np.eye(3), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="points"):
        target.register(np.zeros((10, 4)))
    with pytest.raises(ValueError, match="variant"):
        target.register(np.zeros((10, 3)), variant="nearest")
    with pytest.raises(ValueError, match="initial"):
        target.register(np.zeros((10, 3)), initial=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="beams"):
        scanservo.LineScanner(beams=1)
    with pytest.raises(TypeError, match="opening_angle"):
        scanservo.LineScanner(opening_angle=20.0)
    with pytest.raises(TypeError):
        scanservo.LineScanner(640)
    assert scanservo.LineScanner().params == scanservo.default_config()["scanner"]
    assert scanservo.LineScanner(beams=80).params["beams"] == 80


def _cli_summary(preset, tmp_path):
    import os
    import subprocess

    cli = require_cli()
    out = tmp_path / preset
    subprocess.run([cli, "run", "--preset", preset, "--quiet", "--no-mcap", "--out", str(out)], check=True)
    return json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("preset", ["no-estimation", "estimation"])
def test_simulate_reproduces_the_cli_summary(preset, tmp_path):
    cli = _cli_summary(preset, tmp_path)
    r = scanservo.simulate(preset=preset)
    timing = {"wall_time_s", "realtime_factor", "icp_median_latency_us", "compute"}
    assert {k: v for k, v in r.summary.items() if k not in timing} == {k: v for k, v in cli.items() if k not in timing}
    n = len(r.time)
    assert n == (r.summary["controller_steps"] + 79) // 80
    for name in ["model_error_mm", "pose_estimation_error_deg", "control_error_mm", "total_error_deg", "path_speed_mm_s", "desired_speed_mm_s"]:
        assert getattr(r, name).shape == (n,), name
    assert r.torques.shape == r.q.shape == (n, 7)
    assert len(r.icp) == r.summary["icp_runs"]
    # The series are Rust's buffers handed to numpy (owned by a base object), not copies.
    assert not r.time.flags["OWNDATA"] and r.time.base is not None
    assert not r.torques.flags["OWNDATA"] and r.torques.flags["C_CONTIGUOUS"]


def test_simulate_matches_the_cli_summary_and_rejects_bad_config():
    cfg = scanservo.default_config("no-estimation")
    assert cfg["loop"]["estimation"] is False
    r = scanservo.simulate(preset="no-estimation")
    s = r.summary
    assert 5.0 <= s["max_model_error_mm"] <= 20.0
    assert s["max_control_error_mm"] <= 0.05
    assert len(r.time) == len(r.total_error_mm) == r.torques.shape[0]
    assert r.torques.shape[1] == 7
    # Same seed, same numbers.
    again = scanservo.simulate(preset="no-estimation")
    assert again.summary["max_total_error_mm"] == s["max_total_error_mm"]
    with pytest.raises(ValueError, match="controller_dtt"):
        scanservo.simulate({"loop": {"controller_dtt": 1e-4}})
    with pytest.raises(TypeError):
        scanservo.simulate("fast")


def test_a_long_simulation_can_be_interrupted():
    import _thread
    import signal
    import threading

    # interrupt_main does nothing where SIGINT is not Python's (an earlier test's server or
    # client may have left another handler): Python's own for this test.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    # A minute of simulated rest after the course: longer than the timer on any machine.
    # The run itself raises the interrupt it saw (its message), not Python after the run.
    timer = threading.Timer(0.3, _thread.interrupt_main)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt, match="simulation interrupted"):
            scanservo.simulate({"loop": {"settle_time": 60.0}}, preset="no-estimation")
    finally:
        signal.signal(signal.SIGINT, previous)


def test_sensor_poses_see_the_workpiece():
    poses = scanservo.sensor_poses(10)
    assert poses.shape == (10, 4, 4)
    for p in poses:
        assert np.allclose(p[:3, :3] @ p[:3, :3].T, np.eye(3), atol=1e-12)
        assert np.allclose(p[3], [0, 0, 0, 1])
    mesh = scanservo.Mesh.workpiece(triangles=20_000)
    pts, beams = scanservo.LineScanner().scan(mesh, poses[3])
    assert len(pts) >= 300 and len(beams) == len(pts)
    # The points lie in the fan plane (z = 0 in S), the beams along +y, within the range.
    assert np.allclose(pts[:, 2], 0.0, atol=1e-12)
    assert np.all((pts[:, 1] > 0.18) & (np.linalg.norm(pts, axis=1) < 0.30))


def most_gil_switches(call, calls, trials, enough):
    """Runs `call` `calls` times in each of two threads, `trials` times (stopping once a trial
    shows `enough` switches), and returns the most hand-overs between the threads' completed
    calls. With a huge switch interval the GIL changes hands only where a call releases it:
    if `call` kept it, every trial would show at most the one or two of the threads' start
    and end. When the call is short, the waiting thread often wakes too late to take the GIL
    (and rayon's pool serialises some work), so a single trial may show few switches."""
    def switches():
        log = []

        def work(name):
            for _ in range(calls):
                call()
                log.append(name)

        threads = [threading.Thread(target=work, args=(n,)) for n in "AB"]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert len(log) == 2 * calls
        return sum(a != b for a, b in zip(log, log[1:]))

    old = sys.getswitchinterval()
    sys.setswitchinterval(100.0)
    try:
        counts = []
        for _ in range(trials):
            counts.append(switches())
            if counts[-1] >= enough:
                break
    finally:
        sys.setswitchinterval(old)
    return max(counts)


def test_two_threads_register_at_once():
    mesh = scanservo.Mesh.workpiece(triangles=20_000)
    target = scanservo.IcpTarget(mesh)
    pose = scanservo.sensor_poses(10)[3]
    pts, _ = scanservo.LineScanner().scan(mesh, pose)
    src = (pts - pose[:3, 3]) @ pose[:3, :3]
    most = most_gil_switches(
        lambda: target.register(src, variant="exact_point_to_plane"), 20, 10, 5
    )
    assert most >= 5


def _profile_in_o(mesh, shift):
    """A noisy profile of the workpiece from the §3.4 study's fourth sensor pose, in O, and a
    guess `shift` (m along x) off the truth."""
    pose_s_o = scanservo.sensor_poses(10)[3]
    pts, _ = scanservo.LineScanner().scan(mesh, pose_s_o, seed=7)
    pose_o_s = np.linalg.inv(pose_s_o)
    guess = np.eye(4)
    guess[0, 3] = shift
    return pts @ pose_o_s[:3, :3].T + pose_o_s[:3, 3], guess


def test_register_takes_every_icp_parameter_with_the_rust_defaults():
    mesh = scanservo.Mesh.workpiece(triangles=20_000)
    target = scanservo.IcpTarget(mesh)
    src, guess = _profile_in_o(mesh, 0.0004)
    scenario_icp = scanservo.default_config("estimation")["icp"]
    defaults = scanservo.icp_defaults()
    assert set(scenario_icp) == set(defaults)
    # The scenario's ICP is the default one with the prior (and its damping) of the presets.
    assert {k for k in defaults if defaults[k] != scenario_icp[k]} == {"prior"}
    assert scenario_icp["prior"] == 1e-3 and scenario_icp["damping"] == 3.0
    ours = target.register(src, guess, prior=1e-3, damping=3)
    scenarios = target.register(src, guess, **scenario_icp)
    assert ours.status == scenarios.status == "converged"
    assert np.array_equal(ours.transform, scenarios.transform) and ours.rms == scenarios.rms
    # The keywords reach Rust: without the prior, or with another kernel, the answer moves.
    plain = target.register(src, guess, damping=3)
    assert np.array_equal(plain.transform, target.register(src, guess).transform)
    assert not np.array_equal(plain.transform, ours.transform)
    huber = target.register(src, guess, robust={"kind": "huber", "k": 2e-5})
    assert not np.array_equal(huber.transform, plain.transform)
    # Angles in radians, as in Rust: a 1e-3 deg cap on the rotation rejects a 0.4 mm guess.
    capped = target.register(src, guess, max_rotation=np.radians(1e-3), max_translation=1e-5)
    assert capped.status in ("rejected_rotation", "rejected_translation")
    assert target.register(src, guess, min_points=10_000).status == "too_few_points"
    with pytest.raises(TypeError, match="max_rotation_deg"):
        target.register(src, guess, max_rotation_deg=5.0)
    with pytest.raises(ValueError, match="variant"):
        target.register(src, guess, variant="nearest")
    with pytest.raises(ValueError):
        target.register(src, guess, max_iterations=0)


def test_register_from_the_sensor_origin():
    mesh = scanservo.Mesh.workpiece(triangles=20_000)
    target = scanservo.IcpTarget(mesh)
    src, guess = _profile_in_o(mesh, 0.0004)
    origin = np.linalg.inv(scanservo.sensor_poses(10)[3])[:3, 3]
    params = dict(variant="refined_point_to_plane", max_iterations=30)
    plain = target.register(src, guess, **params)
    along = target.register(src, guess, sensor_origin=origin, **params)
    assert plain.status == along.status == "converged"
    # Both fit the profile to the scanner's noise (65 µm); the lever arms differ, so do the
    # answers.
    for r in (plain, along):
        assert r.rms < 1e-4
    assert not np.array_equal(plain.transform, along.transform)
    with pytest.raises(ValueError, match="sensor_origin"):
        target.register(src, guess, sensor_origin=origin[:2])
    with pytest.raises(ValueError, match="sensor_origin"):
        target.register(src, guess, sensor_origin=[np.nan, 0.0, 0.0])
    # Correspondences along the beams: the same fit, and only with the beams' origin.
    projective = target.register(src, guess, sensor_origin=origin, **{**params, "variant": "projective_point_to_plane"})
    assert projective.status == "converged" and projective.rms < 1e-4
    assert np.allclose(projective.transform, along.transform, atol=1e-3)
    with pytest.raises(ValueError, match="sensor origin"):
        target.register(src, guess, variant="projective_point_to_plane")


def test_stub_literals_match_the_native_module():
    stub = pathlib.Path(scanservo.__file__).with_name("_native.pyi").read_text()
    literals = {}
    for node in ast.parse(stub).body:
        value = getattr(node, "value", None)
        if isinstance(node, ast.Assign) and isinstance(value, ast.Subscript) and getattr(value.value, "id", "") == "Literal":
            name = node.targets[0].id
            elts = node.value.slice.elts if isinstance(node.value.slice, ast.Tuple) else [node.value.slice]
            literals[name] = [e.value for e in elts]
    assert literals["Status"] == scanservo.ICP_STATUSES
    assert literals["Preset"] == list(scanservo.PRESETS)
    target = scanservo.IcpTarget(np.eye(3), np.array([[0, 1, 2]]))
    for variant in literals["Variant"]:
        r = target.register(np.eye(3), sensor_origin=[0.0, 0.0, 1.0], variant=variant)
        assert r.status == "too_few_points"
    for tessellation in literals["Tessellation"]:
        assert len(scanservo.Mesh.workpiece(triangles=1000, tessellation=tessellation)) > 500


def test_version_is_the_crates_version():
    cargo = (pathlib.Path(__file__).resolve().parents[2] / "Cargo.toml").read_text()
    assert f'version = "{scanservo.__version__}"' in cargo


def test_paths_may_be_pathlib(tmp_path):
    mesh = scanservo.Mesh.workpiece(triangles=2_000)
    path = tmp_path / "part.stl"
    mesh.save_stl(path, scale=1e3)
    back = scanservo.Mesh.load(path, scale=1e-3)
    assert len(back) == len(mesh)
    assert np.allclose(np.sort(back.vertices, axis=0), np.sort(mesh.vertices, axis=0), atol=1e-9)
    urdf = pathlib.Path(__file__).resolve().parents[2] / "crates" / "kinematics" / "data" / "iiwa14.urdf"
    robot = scanservo.Robot.from_urdf(urdf, "iiwa_link_0", "iiwa_link_ee")
    assert robot.nq == 7


def test_two_threads_call_fk_at_once():
    robot = scanservo.Robot.iiwa14()
    qs = iter(np.random.default_rng(3).uniform(-1, 1, (80_000, 7)))
    assert most_gil_switches(lambda: robot.fk(next(qs)), 2000, 20, 20) >= 20


def test_config_takes_numpy_values_and_names_bad_ones():
    short = {"trajectory": {"length": np.float64(0.01)}, "loop": {"settle_time": 0.1}}
    short["robot"] = {"model_error_d_y": np.full(7, 0.001)}
    r = scanservo.simulate(short, preset="no-estimation")
    assert 1.0 < r.summary["max_model_error_mm"] < 20.0
    with pytest.raises(TypeError, match="robot.model_error_d_y"):
        scanservo.simulate({"robot": {"model_error_d_y": object()}}, preset="no-estimation")


def test_a_run_that_stops_early_raises_with_what_ran():
    # An integral gain a thousand times too large drives the arm into a joint limit.
    unstable = {"controller": {"translation": {"ki": [1e9, 1e9, 1e9]}}}
    with pytest.raises(scanservo.SimulationError, match="joint 7 left its limits") as info:
        scanservo.simulate(unstable, preset="no-estimation")
    r = info.value.result
    assert 0.0 < r.summary["sim_time_s"] < 0.5
    assert r.summary["controller_steps"] == round(r.summary["sim_time_s"] / 125e-6)
    assert len(r.time) == r.q.shape[0] > 0 and r.q.shape[1] == 7


def test_the_precision_preset_reports_what_it_learnt(tmp_path):
    short = {"trajectory": {"length": 0.01}, "loop": {"settle_time": 0.1, "scan_period": 0.005}}
    r = scanservo.simulate(short, preset="precision")
    s = r.summary
    assert s["lock_time_s"] is not None and s["lock_time_s"] < 1.0
    c = s["calibration"]
    # One profile at a time within a period's budget: the lock-on's attempt is spread
    # over the first profiles.
    assert c["locked_at_s"] is not None and c["locked_at_s"] <= 0.05
    assert len(c["twists"]) == len(c["sd"]) == len(c["truth"]) == 8
    # The real arm's model error is 14 mm; the learnt model predicts it within 0.1 mm.
    assert s["max_model_error_mm"] > 10.0 and c["course_error_mm"] < 0.1
    assert len(r.calibration["twists"]) == 8 and len(r.calibration["information"]) == 48
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(r.calibration))
    later = scanservo.simulate({**short, "estimator": {"start_from": str(path)}}, preset="precision")
    assert later.summary["calibration"]["course_error_mm"] < 0.1
    thesis = scanservo.simulate(short, preset="estimation")
    assert thesis.summary["calibration"] is None and thesis.calibration is None


def test_elastic_joints_and_a_process_force_from_a_dict():
    short = {"trajectory": {"length": 0.01}, "loop": {"settle_time": 0.1}}
    faults = {
        "elastic": {"enabled": True, "stiffness": 2e4, "compensation": True},
        "process_force": {"force": [0.0, 0.0, -20.0], "from": 0.2, "feedforward": True},
    }
    r = scanservo.simulate({**short, "faults": faults}, preset="no-estimation")
    f = r.summary["faults"]
    # One stiffness for all joints (a number); the compensation leaves 10 % of the sag unread.
    assert 0.05 < f["max_deflection_mm"] < 1.0
    assert f["max_process_force_n"] == pytest.approx(20.0)
    with pytest.raises(ValueError, match="faults.elastic.stiffness"):
        scanservo.simulate({**short, "faults": {"elastic": {"enabled": True, "stiffness": [1.0, 2.0]}}})


def test_faults_from_a_dict_are_injected_and_reported():
    short = {"trajectory": {"length": 0.01}, "loop": {"settle_time": 0.1, "scan_period": 0.005}}
    faults = {
        "dropouts": {"windows": [[0.5, 0.6]]},
        "outliers": {"fraction": 0.05},
        "slips": [{"at": 1.2, "translation": [0.0, 0.0, -5e-4]}],
    }
    icp = {"robust": {"kind": "adaptive_tukey", "factor": 4.685, "min": 5e-5}}
    r = scanservo.simulate({**short, "faults": faults, "icp": icp}, preset="precision")
    f = r.summary["faults"]
    # A profile every 5 ms in [0.5, 0.6): 20 never arrive.
    assert f["dropped_profiles"] == 20 and f["longest_dropout_s"] > 0.09
    assert f["spurious_points"] > 0
    assert [s["at_s"] for s in f["slips"]] == [1.2]
    kinds = [e["kind"] for e in f["events"]]
    assert {"dropout_began", "dropout_ended", "slipped", "locked_on"} <= set(kinds)
    assert all("accepted" in rec and "rms_m" in rec for rec in r.icp)
    with pytest.raises(ValueError, match="faults.outliers.fraction"):
        scanservo.simulate({**short, "faults": {"outliers": {"fraction": 2.0}}}, preset="precision")
    assert "realistic" in scanservo.PRESETS


def test_a_registrar_one_profile_at_a_time_from_a_dict():
    # A profile every ms; each registration counted 1000 times its measured compute time (a
    # registrar 1000x slower): most profiles arrive while it is busy. Every profile is then
    # registered or counted as busy, none lost.
    loop = {"settle_time": 0.1, "scan_period": 0.001, "icp_latency_measured": True}
    short = {"trajectory": {"length": 0.01}}
    every = scanservo.simulate({**short, "loop": loop}).summary
    slow = {**loop, "icp_one_at_a_time": True, "icp_compute_scale": 1000.0}
    one = scanservo.simulate({**short, "loop": slow}).summary
    assert every["faults"]["busy_profiles"] == 0
    assert one["faults"]["busy_profiles"] > every["icp_runs"] // 2
    assert one["icp_runs"] + one["faults"]["busy_profiles"] == every["icp_runs"]
    with pytest.raises(ValueError, match="loop.icp_one_at_a_time"):
        scanservo.simulate({**short, "loop": {"icp_one_at_a_time": True}})
    with pytest.raises(ValueError, match="loop.icp_compute_scale"):
        scanservo.simulate({**short, "loop": {**loop, "icp_compute_scale": -1.0}})


def test_estimator_study_rows_are_the_runs_of_their_keys():
    import tomllib

    rows = scanservo.estimator_study(random_draws=1, seed=3, course_length=0.003)
    assert len(rows) == 3 * 5
    assert {r["estimator"] for r in rows} == {"thesis", "precision", "precision, fused control"}
    assert all(r["error"] is None and r["profiles"] > 0 for r in rows)
    row = next(r for r in rows if r["estimator"] == "precision" and r["scenario"] == "5x speed")
    again = scanservo.simulate(tomllib.loads(row["keys"]), preset="precision")
    assert again.summary["max_total_error_mm"] == row["max_total_error_mm"]
    with pytest.raises(ValueError, match="course_length"):
        scanservo.estimator_study(course_length=-1.0)


def test_a_raster_course_reports_its_passes_and_contact_points():
    course = {
        "kind": "raster", "start": [-0.02, 0.0, 0.1], "pass_length": 0.02,
        "pass_step": [0.0, 0.006, 0.0], "passes": 2,
    }
    r = scanservo.simulate({"path": course}, preset="estimation")
    assert [s["name"] for s in r.summary["sections"]] == ["pass 0", "turn 0", "pass 1"]
    assert r.contact_o_mm.shape == (len(r.time), 3)
    # From the first pass's start (x = -20 mm, y = 0) back along the second, 6 mm across.
    np.testing.assert_allclose(r.contact_o_mm[0, :2], [-20.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(r.contact_o_mm[-1, :2], [-20.0, 6.0], atol=1e-3)
    with pytest.raises(ValueError, match="waypoint 1"):
        scanservo.simulate({"path": {"kind": "spline", "waypoints": [[0.0, 0.01, 0.0219], [0.02, 0.01, 0.3]]}})
