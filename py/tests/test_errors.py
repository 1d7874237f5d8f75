"""Bad arguments are errors naming the argument and what it takes; a scanner's missing
beams (NaN rows) are left out of a registration; a unit mismatch is named in a warning."""

import re
import warnings

import numpy as np
import pytest

import scanservo


@pytest.fixture(scope="module")
def profile():
    mesh = scanservo.Mesh.workpiece(20_000)
    pose_s_o = scanservo.sensor_poses(10)[3]
    points_s, _ = scanservo.LineScanner().scan(mesh, pose_s_o, seed=1)
    pose_o_s = np.linalg.inv(pose_s_o)
    return mesh, scanservo.IcpTarget(mesh), points_s @ pose_o_s[:3, :3].T + pose_o_s[:3, 3]


@pytest.mark.parametrize(
    "keywords, message",
    [
        ({"max_iterations": -1}, "`max_iterations` = -1: expected a whole number >= 0 (default 6"),
        ({"max_iterations": 2.5}, "`max_iterations` = 2.5: expected a whole number >= 0"),
        ({"damping": "x"}, "`damping` = 'x': expected a number (default 3.0"),
        ({"variant": "foo"}, "`variant` = 'foo': expected one of its names"),
        ({"robust": "hubr"}, '`robust` = "hubr": expected one of none, huber, tukey, adaptive_tukey or a dict'),
        ({"robust": {"kind": "huber"}}, "`robust` = {'kind': 'huber'}"),
    ],
)
def test_a_bad_icp_parameter_is_named_with_what_it_takes(profile, keywords, message):
    _, target, points = profile
    with pytest.raises(ValueError, match=re.escape(message)):
        target.register(points, **keywords)


def test_an_unknown_keyword_lists_every_argument(profile):
    _, target, points = profile
    with pytest.raises(TypeError) as e:
        target.register(points, foo=1)
    text = str(e.value)
    assert "unexpected keyword argument foo" in text
    for name in ["points", "initial", "sensor_origin", "drop_nonfinite", "max_iterations", "robust", "prior"]:
        assert name in text, name


def test_a_robust_kernel_by_name_is_that_kernel_with_its_usual_threshold(profile):
    _, target, points = profile
    start = np.eye(4)
    start[0, 3] = 0.002
    # Huber's 1.345 sigma at the scanner's 65 um.
    named = target.register(points, start, robust="huber")
    spelled = target.register(points, start, robust={"kind": "huber", "k": 1.345 * 65e-6})
    assert np.array_equal(named.transform, spelled.transform) and named.status == "converged"
    plain = target.register(points, start)
    assert not np.array_equal(named.transform, plain.transform)


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda m, p: scanservo.LineScanner().scan(m, p, seed=-1), ValueError, "`seed` must be a whole number from 0 to 2**64 - 1, got -1"),
        (lambda m, p: scanservo.LineScanner().scan(m, p, seed=2.5), TypeError, "`seed` must be a whole number from 0 to 2**64 - 1, got 2.5"),
        (lambda m, p: scanservo.sensor_poses(-1), ValueError, "`count` must be a whole number"),
        (lambda m, p: scanservo.Mesh.workpiece(-3), ValueError, "`triangles` must be a whole number"),
        (lambda m, p: scanservo.LineScanner(beams=-1), ValueError, "`beams` = -1: expected a whole number >= 0 (default 640"),
        (lambda m, p: scanservo.LineScanner(beams=2.5), ValueError, "`beams` = 2.5: expected a whole number >= 0"),
        (lambda m, p: scanservo.Mesh(np.eye(3), np.array([[0, 1, 2.7]])), ValueError, "`faces` row 0 is [0.0, 1.0, 2.7]: vertex indices are whole numbers"),
    ],
)
def test_a_bad_argument_is_named_with_its_range(profile, call, error, message):
    mesh, _, _ = profile
    with pytest.raises(error, match=re.escape(message)):
        call(mesh, scanservo.sensor_poses(10)[3])


def test_numpy_integers_and_whole_floats_are_taken(profile):
    mesh, _, _ = profile
    pose = scanservo.sensor_poses(np.int64(10))[3]
    a = scanservo.LineScanner().scan(mesh, pose, seed=np.uint32(3))[0]
    assert np.array_equal(a, scanservo.LineScanner().scan(mesh, pose, seed=3)[0])
    # Indices stored as floats (from a CSV, say) are the same mesh when whole.
    assert np.array_equal(scanservo.Mesh(mesh.vertices, mesh.faces.astype(float)).faces, mesh.faces)


def test_nan_rows_are_missing_beams_left_out(profile):
    _, target, points = profile
    holed = points.copy()
    holed[[3, 10, 11]] = np.nan
    holed[20, 1] = np.inf
    kept = np.delete(points, [3, 10, 11, 20], axis=0)
    reg = target.register(holed)
    assert reg.points_dropped == 4 and target.register(points).points_dropped == 0
    assert np.array_equal(reg.transform, target.register(kept).transform)
    with pytest.raises(ValueError, match=re.escape("`points` row 3 is not finite")):
        target.register(holed, drop_nonfinite=False)


def test_a_unit_mismatch_is_named_in_a_warning(profile):
    mesh, target, points = profile
    with pytest.warns(UserWarning, match=r"are the points in mm and the mesh in m\? \(multiply the points by 1e-3\)"):
        reg = target.register(points * 1e3)
    assert reg.status == "rejected_translation"
    big = scanservo.IcpTarget(scanservo.Mesh(mesh.vertices * 1e3, mesh.faces))
    with pytest.warns(UserWarning, match=r"is the mesh in mm and the points in m\?"):
        big.register(points)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert target.register(points).status == "converged"
