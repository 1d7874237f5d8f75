//! Second-order jets: a value with its first and second derivative along one parameter,
//! propagated exactly by the chain and product rules. The contact frame's derivatives with
//! respect to the arc length come out of the same expressions as the frame itself.

use nalgebra::Vector3;

/// A scalar with its first and second derivative.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jet {
    /// Value.
    pub v: f64,
    /// First derivative.
    pub d: f64,
    /// Second derivative.
    pub dd: f64,
}

/// A 3-vector with its first and second derivative.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jet3 {
    /// Value.
    pub v: Vector3<f64>,
    /// First derivative.
    pub d: Vector3<f64>,
    /// Second derivative.
    pub dd: Vector3<f64>,
}

impl Jet {
    /// √x.
    pub fn sqrt(self) -> Jet {
        let r = self.v.sqrt();
        Jet {
            v: r,
            d: self.d / (2.0 * r),
            dd: self.dd / (2.0 * r) - self.d * self.d / (4.0 * r * r * r),
        }
    }
    /// 1 / x.
    pub fn recip(self) -> Jet {
        let r = 1.0 / self.v;
        Jet {
            v: r,
            d: -self.d * r * r,
            dd: -self.dd * r * r + 2.0 * self.d * self.d * r * r * r,
        }
    }
}

impl Jet3 {
    /// a · b.
    pub fn dot(&self, b: &Jet3) -> Jet {
        Jet {
            v: self.v.dot(&b.v),
            d: self.d.dot(&b.v) + self.v.dot(&b.d),
            dd: self.dd.dot(&b.v) + 2.0 * self.d.dot(&b.d) + self.v.dot(&b.dd),
        }
    }
    /// a × b.
    pub fn cross(&self, b: &Jet3) -> Jet3 {
        Jet3 {
            v: self.v.cross(&b.v),
            d: self.d.cross(&b.v) + self.v.cross(&b.d),
            dd: self.dd.cross(&b.v) + 2.0 * self.d.cross(&b.d) + self.v.cross(&b.dd),
        }
    }
    /// s a.
    pub fn scale(&self, s: Jet) -> Jet3 {
        Jet3 {
            v: self.v * s.v,
            d: self.d * s.v + self.v * s.d,
            dd: self.dd * s.v + self.d * (2.0 * s.d) + self.v * s.dd,
        }
    }
    /// a - b.
    pub fn sub(&self, b: &Jet3) -> Jet3 {
        Jet3 {
            v: self.v - b.v,
            d: self.d - b.d,
            dd: self.dd - b.dd,
        }
    }
    /// a / |a|.
    pub fn normalize(&self) -> Jet3 {
        self.scale(self.dot(self).sqrt().recip())
    }
}
