"""The dynamics of scanservo's URDF loader against Pinocchio (an independent
implementation) on real arms: the bundled UR10 (6 joints, examples/ur10) and the iiwa 14
(7 joints): mass matrix, gravity, RNEA and forward kinematics at random states, with and
without rotor inertias (armature)."""

import pathlib

import numpy as np
import pytest

import scanservo

from conftest import require_module

pin = require_module("pinocchio")

ROOT = pathlib.Path(__file__).resolve().parents[2]
ARMS = [
    (ROOT / "examples" / "ur10" / "ur10_robot.urdf", "base_link", "tool0"),
    (ROOT / "crates" / "kinematics" / "data" / "iiwa14.urdf", "iiwa_link_0", "iiwa_link_ee"),
]


@pytest.mark.parametrize("armature", [False, True], ids=["rigid", "armature"])
@pytest.mark.parametrize("urdf, base, tip", ARMS, ids=["ur10", "iiwa14"])
def test_dynamics_match_pinocchio(urdf, base, tip, armature):
    ours = scanservo.Robot.from_urdf(urdf, base, tip)
    model = pin.buildModelFromUrdf(str(urdf))
    assert ours.nq == model.nq
    if armature:
        # Rotor inertias reflected to the joints, on M's diagonal and in the RNEA.
        b = np.linspace(0.3, 0.01, model.nq)
        ours = ours.with_armature(b)
        model.armature = b
        with pytest.raises(ValueError, match="armature"):
            ours.with_armature(-b)
    data = model.createData()
    tip_id = model.getFrameId(tip)
    rng = np.random.default_rng(2026)
    for _ in range(20):
        q = rng.uniform(-2.5, 2.5, model.nq)
        v = rng.uniform(-1.5, 1.5, model.nq)
        a = rng.uniform(-3.0, 3.0, model.nq)
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        assert np.allclose(ours.mass_matrix(q), m, rtol=0, atol=1e-9)
        assert np.allclose(ours.gravity(q), pin.computeGeneralizedGravity(model, data, q), rtol=0, atol=1e-9)
        assert np.allclose(ours.rnea(q, v, a), pin.rnea(model, data, q, v, a), rtol=0, atol=1e-9)
        assert np.allclose(ours.nonlinear_effects(q, v), pin.nonLinearEffects(model, data, q, v), rtol=0, atol=1e-9)
        pin.framesForwardKinematics(model, data, q)
        assert np.allclose(ours.fk(q), data.oMf[tip_id].homogeneous, rtol=0, atol=1e-12)

