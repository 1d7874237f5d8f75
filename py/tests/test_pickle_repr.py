"""The objects a worker process needs (`Robot`, `Mesh`, `LineScanner`, `IcpTarget`) and the
`Registration` it sends back pickle and load to the same results, through `pickle`, a
spawned process pool and a Dask LocalCluster (whose arrays arrive unaligned); every
object's repr is short and says what it is."""

import concurrent.futures
import multiprocessing
import operator
import os
import pickle

import numpy as np
import pytest

import scanservo

from conftest import require_module

UR10 = os.path.join(os.path.dirname(__file__), "..", "..", "examples", "ur10", "ur10_robot.urdf")


def _robot():
    return (
        scanservo.Robot.from_urdf(UR10, "base_link", "tool0")
        .with_kinematic_errors(np.full(6, 1e-3), np.linspace(-0.01, 0.01, 6))
        .with_armature(np.full(6, 0.2))
    )


def _profile(mesh):
    """A noisy profile of `mesh` in O and the pose that took it."""
    pose_s_o = scanservo.sensor_poses(5)[2]
    points_s, _ = scanservo.LineScanner().scan(mesh, pose_s_o, seed=3)
    pose_o_s = np.linalg.inv(pose_s_o)
    return points_s @ pose_o_s[:3, :3].T + pose_o_s[:3, 3], pose_s_o


def _start():
    """2 mm and 0.5 deg off."""
    c, s = np.cos(np.radians(0.5)), np.sin(np.radians(0.5))
    start = np.eye(4)
    start[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    start[:3, 3] = [0.002, 0.0, 0.0]
    return start


def _results(robot, mesh, scanner, target):
    """What each object computes, as arrays to compare bit for bit."""
    q = np.linspace(0.1, 0.6, robot.nq)
    points, pose = _profile(mesh)
    reg = target.register(points, _start(), variant="exact_point_to_plane")
    return [
        robot.rnea(q, 0.5 * q, -q),
        robot.fk(q),
        robot.mass_matrix(q),
        mesh.vertices,
        mesh.faces,
        scanner.scan(mesh, pose, seed=11)[0],
        reg.transform,
        np.array([reg.rms, reg.iterations]),
    ]


def _assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.shape == y.shape and np.array_equal(x, y)


@pytest.fixture(scope="module")
def objects():
    mesh = scanservo.Mesh.workpiece(20_000)
    return _robot(), mesh, scanservo.LineScanner(beams=200, noise_sigma=5e-5), scanservo.IcpTarget(mesh)


def test_pickled_objects_load_to_the_same_results(objects):
    loaded = pickle.loads(pickle.dumps(objects))
    _assert_same(_results(*objects), _results(*loaded))
    # A loaded robot is the same model, errors and armature included: it differs from the
    # nominal arm as the original does.
    nominal = scanservo.Robot.from_urdf(UR10, "base_link", "tool0")
    q = np.full(6, 0.3)
    assert not np.array_equal(nominal.fk(q), loaded[0].fk(q))
    assert scanservo.LineScanner(**loaded[2].params).params == objects[2].params
    # A registration (what a worker sends back) keeps every field.
    points, _ = _profile(objects[1])
    reg = objects[3].register(points, _start())
    back = pickle.loads(pickle.dumps(reg))
    for name in ("iterations", "status", "rms", "num_correspondences", "degenerate", "weak_directions"):
        assert getattr(back, name) == getattr(reg, name), name
    assert np.array_equal(back.transform, reg.transform) and np.array_equal(back.eigenvalues, reg.eigenvalues)
    iiwa = pickle.loads(pickle.dumps(scanservo.Robot.iiwa14()))
    assert np.array_equal(iiwa.gravity(np.full(7, 0.2)), scanservo.Robot.iiwa14().gravity(np.full(7, 0.2)))


def test_objects_go_to_spawned_processes(objects):
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
        remote = pool.submit(_results, *objects).result(timeout=300)
    _assert_same(_results(*objects), remote)


def test_objects_go_to_a_dask_cluster(objects):
    distributed = require_module("distributed")
    robot, mesh, _, target = objects
    q = np.linspace(0.1, 0.6, 6)
    points, _ = _profile(mesh)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            tau = client.submit(operator.methodcaller("rnea", q, q, q), robot).result(timeout=300)
            reg = client.submit(operator.methodcaller("register", points, _start()), target).result(timeout=300)
    assert np.array_equal(tau, robot.rnea(q, q, q))
    assert np.array_equal(reg.transform, target.register(points, _start()).transform)


def test_reprs_are_short_and_say_what_the_object_is(objects):
    robot, mesh, scanner, target = objects
    assert repr(robot).startswith('Robot("ur10", nq=6, base_link -> tool0, joint limits (deg) [-360..360')
    assert repr(scanservo.Robot.iiwa14()).startswith('Robot("iiwa14", nq=7, iiwa_link_0 -> iiwa_link_ee')
    assert repr(scanner) == "LineScanner(200 beams over 21.4 deg, 190-290 mm, every 0.3 ms, noise σ 50 µm)"
    assert repr(target) == f"IcpTarget({len(mesh)} triangles, {mesh.surface_area():.4f} m² of surface)"
    run = scanservo.simulate({"trajectory": {"length": 0.005}}, preset="precision")
    text = repr(run)
    assert len(text) < 2000, text
    assert text.startswith("SimResult(preset 'precision', seed 1")
    assert f"{run.summary['max_total_error_mm']:.4f} mm" in text
    assert f"icp: {len(run.icp)} dicts" in text
    table = run.icp_table()
    assert len(table) == len(run.icp) and table["rms_m"].tolist() == [r["rms_m"] for r in run.icp]
    assert table["work.centroid"].tolist() == [r["work"]["centroid"] for r in run.icp]


def test_unaligned_arrays_are_read_as_aligned_ones(objects):
    robot, mesh, _, target = objects
    q = np.linspace(0.1, 0.6, 6)
    buffer = bytearray(q.nbytes + 1)
    unaligned = np.frombuffer(buffer, dtype=np.float64, count=6, offset=1)
    unaligned[:] = q
    assert not unaligned.flags.aligned
    assert np.array_equal(robot.fk(unaligned), robot.fk(q))
    points, _ = _profile(mesh)
    raw = bytearray(points.nbytes + 3)
    shifted = np.frombuffer(raw, dtype=np.float64, count=points.size, offset=3).reshape(points.shape)
    shifted[:] = points
    assert np.array_equal(target.register(shifted, _start()).transform, target.register(points, _start()).transform)


def test_the_pose_series_give_the_scalar_errors():
    run = scanservo.simulate({"trajectory": {"length": 0.005}}, preset="precision")
    n = len(run.time)
    for name in ["contact_real_w", "contact_estimated_w", "contact_nominal_w"]:
        poses = getattr(run, name)
        assert poses.shape == (n, 7)
        assert np.allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0)
    for six, mm, deg in [
        (run.total_error_6d, run.total_error_mm, run.total_error_deg),
        (run.pose_estimation_error_6d, run.pose_estimation_error_mm, run.pose_estimation_error_deg),
    ]:
        assert six.shape == (n, 6)
        assert np.allclose(np.linalg.norm(six[:, :3], axis=1), mm, rtol=1e-9, atol=1e-12)
        assert np.allclose(np.linalg.norm(six[:, 3:], axis=1), deg, rtol=1e-9, atol=1e-9)
    # K̃ and K̂ apart by the pose-estimation error, in W.
    gap = np.linalg.norm(run.contact_real_w[:, :3] - run.contact_estimated_w[:, :3], axis=1) * 1e3
    assert np.allclose(gap, run.pose_estimation_error_mm, rtol=1e-9, atol=1e-12)
    # K and K̃ by the model error.
    gap = np.linalg.norm(run.contact_real_w[:, :3] - run.contact_nominal_w[:, :3], axis=1) * 1e3
    assert np.allclose(gap, run.model_error_mm, rtol=1e-9, atol=1e-12)
