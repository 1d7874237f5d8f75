//! Rigid-body inertia: mass, centre of mass and rotational inertia.

use nalgebra::{Matrix3, Vector3};

/// Inertial parameters of a rigid body expressed in some body frame.
///
/// `com` is the centre of mass (m) and `inertia_com` the rotational inertia about the centre
/// of mass (kg m²), both in the body frame's coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertia {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the body frame (m).
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, body frame axes (kg m²).
    pub inertia_com: Matrix3<f64>,
}

impl Default for Inertia {
    fn default() -> Self {
        Self::zero()
    }
}

impl Inertia {
    /// A massless body.
    pub fn zero() -> Self {
        Self {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia_com: Matrix3::zeros(),
        }
    }

    /// A body from its mass, centre of mass and inertia about the centre of mass.
    pub fn new(mass: f64, com: Vector3<f64>, inertia_com: Matrix3<f64>) -> Self {
        Self {
            mass,
            com,
            inertia_com,
        }
    }

    /// Rotational inertia about the body frame's origin (parallel-axis theorem):
    /// `I_o = I_c + m (|c|² I - c cᵀ)`.
    pub fn inertia_origin(&self) -> Matrix3<f64> {
        self.inertia_com
            + self.mass
                * (Matrix3::identity() * self.com.norm_squared() - self.com * self.com.transpose())
    }

    /// The same body seen from another frame A, given the pose of the body frame in A
    /// (`rot_a_b`, `trans_a_b`).
    pub fn transformed(&self, rot_a_b: &Matrix3<f64>, trans_a_b: &Vector3<f64>) -> Self {
        Self {
            mass: self.mass,
            com: rot_a_b * self.com + trans_a_b,
            inertia_com: rot_a_b * self.inertia_com * rot_a_b.transpose(),
        }
    }

    /// The lumped body of `self` and `other` (both in the same frame).
    pub fn combined(&self, other: &Self) -> Self {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return Self::zero();
        }
        let com = (self.mass * self.com + other.mass * other.com) / mass;
        let shift = |b: &Self| {
            let d = b.com - com;
            b.inertia_com + b.mass * (Matrix3::identity() * d.norm_squared() - d * d.transpose())
        };
        Self {
            mass,
            com,
            inertia_com: shift(self) + shift(other),
        }
    }

    /// The inertia of a solid cuboid of the given full edge lengths centred at `com`.
    pub fn cuboid(mass: f64, com: Vector3<f64>, size: Vector3<f64>) -> Self {
        let (x2, y2, z2) = (size.x * size.x, size.y * size.y, size.z * size.z);
        let k = mass / 12.0;
        Self {
            mass,
            com,
            inertia_com: Matrix3::from_diagonal(&Vector3::new(
                k * (y2 + z2),
                k * (x2 + z2),
                k * (x2 + y2),
            )),
        }
    }

    /// True when the inertia about the centre of mass is symmetric positive definite
    /// (tested by a Cholesky factorisation).
    pub fn is_positive_definite(&self) -> bool {
        let i = &self.inertia_com;
        if (i - i.transpose()).abs().max() > 1e-12 * i.abs().max().max(1e-300) {
            return false;
        }
        i.cholesky().is_some()
    }
}
