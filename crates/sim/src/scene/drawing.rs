//! A course drawn in space before it is laid onto the surface: straight legs and circular
//! arcs (a polyline with rounded corners, a raster's passes and turns), each piece in a named
//! section, with marks where the course may rest.

use nalgebra::Vector3;
use scanservo_control::Path;

use crate::error::{Result, SimError};

/// One piece of a drawing.
#[derive(Debug, Clone, Copy)]
enum Piece {
    /// From `a` to `b`.
    Leg { a: Vector3<f64>, b: Vector3<f64> },
    /// Around `center` from `center - radius * inward` (tangent `along` there), turning
    /// toward `inward` by `angle` rad.
    Arc {
        center: Vector3<f64>,
        inward: Vector3<f64>,
        along: Vector3<f64>,
        radius: f64,
        angle: f64,
    },
}

impl Piece {
    fn length(&self) -> f64 {
        match *self {
            Piece::Leg { a, b } => (b - a).norm(),
            Piece::Arc { radius, angle, .. } => radius * angle,
        }
    }

    /// The point `s` m along the piece and the unit tangent there.
    fn at(&self, s: f64) -> (Vector3<f64>, Vector3<f64>) {
        match *self {
            Piece::Leg { a, b } => {
                let t = (b - a).normalize();
                (a + t * s, t)
            }
            Piece::Arc {
                center,
                inward,
                along,
                radius,
                angle: _,
            } => {
                let phi = s / radius;
                let (sin, cos) = phi.sin_cos();
                let point = center + (-inward * cos + along * sin) * radius;
                (point, inward * sin + along * cos)
            }
        }
    }
}

/// Legs and arcs end to end, each in a section.
#[derive(Debug, Clone, Default)]
pub(super) struct Drawing {
    pieces: Vec<(Piece, usize)>,
    /// Or a smooth curve instead of the pieces, its sections between the marks.
    guide: Option<Path>,
    /// Arc length at the start of each piece, and the total last.
    starts: Vec<f64>,
    /// The sections' names, by index.
    pub(super) sections: Vec<String>,
    /// Arc lengths where the course may rest (a waypoint, a pass end).
    pub(super) marks: Vec<f64>,
}

impl Drawing {
    fn push(&mut self, piece: Piece, section: usize) {
        if self.starts.is_empty() {
            self.starts.push(0.0);
        }
        let end = self.length() + piece.length();
        self.pieces.push((piece, section));
        self.starts.push(end);
    }

    /// The drawing's length (m).
    pub(super) fn length(&self) -> f64 {
        match &self.guide {
            Some(guide) => guide.length(),
            None => self.starts.last().copied().unwrap_or(0.0),
        }
    }

    /// The smooth `guide` as a drawing, the `sections` between the arc lengths `waypoints`
    /// (its first and last at the ends), the interior ones its marks.
    pub(super) fn guide(guide: Path, waypoints: &[f64], sections: Vec<String>) -> Self {
        Self {
            guide: Some(guide),
            marks: waypoints[1..waypoints.len() - 1].to_vec(),
            sections,
            ..Self::default()
        }
    }

    /// The point of the guide `s` m along (past its ends: its end polynomials continued),
    /// its tangent and section.
    fn on_guide(&self, guide: &Path, s: f64) -> (Vector3<f64>, Vector3<f64>, usize) {
        let section = self.marks.partition_point(|&m| m <= s);
        let f = guide.frame(s.clamp(0.0, guide.length()));
        (guide.position_continued(s), f.d_position, section)
    }

    /// The point `s` m along the drawing (before its start and past its end: on the end
    /// pieces continued), its unit tangent and section.
    pub(super) fn at(&self, s: f64) -> (Vector3<f64>, Vector3<f64>, usize) {
        if let Some(guide) = &self.guide {
            return self.on_guide(guide, s);
        }
        let k = self.starts[1..]
            .partition_point(|&end| end < s)
            .min(self.pieces.len() - 1);
        let (piece, section) = self.pieces[k];
        // Off the ends the end pieces go on: a leg straight, an arc round its circle.
        let (p, t) = piece.at(s - self.starts[k]);
        (p, t, section)
    }

    /// Straight legs between `waypoints`, every corner rounded by an arc of `radius`; leg k
    /// (and the corner that ends it) in section `section_of_leg(k)`. The interior
    /// waypoints k with `rest_at(k)` are marks, at the middle of their corners.
    pub(super) fn polyline(
        waypoints: &[Vector3<f64>],
        radius: f64,
        sections: Vec<String>,
        section_of_leg: impl Fn(usize) -> usize,
        rest_at: impl Fn(usize) -> bool,
    ) -> Result<Self> {
        let legs = waypoints.len() - 1;
        let dir = |k: usize| (waypoints[k + 1] - waypoints[k]).normalize();
        // How far each corner's arc cuts back its two legs, and its turn angle.
        let mut cut = vec![0.0; waypoints.len()];
        let mut turn = vec![0.0; waypoints.len()];
        for k in 1..legs {
            let (a, b) = (dir(k - 1), dir(k));
            let angle = a.cross(&b).norm().atan2(a.dot(&b));
            if angle > 170f64.to_radians() {
                return Err(SimError::Config(format!(
                    "`path.waypoints`: the course turns back at waypoint {k} ({:.1} deg)",
                    angle.to_degrees()
                )));
            }
            turn[k] = angle;
            cut[k] = radius * (angle / 2.0).tan();
        }
        for k in 0..legs {
            let leg = (waypoints[k + 1] - waypoints[k]).norm();
            if cut[k] + cut[k + 1] > leg * (1.0 + 1e-9) {
                return Err(SimError::Config(format!(
                    "`path.corner_radius`: {radius} m corners need {:.4} m of the leg from \
                     waypoint {k} to {}, which is {leg:.4} m long",
                    cut[k] + cut[k + 1],
                    k + 1
                )));
            }
        }
        let mut d = Drawing {
            sections,
            ..Self::default()
        };
        for k in 0..legs {
            let t = dir(k);
            let (a, b) = (waypoints[k] + t * cut[k], waypoints[k + 1] - t * cut[k + 1]);
            if (b - a).norm() > 1e-12 {
                d.push(Piece::Leg { a, b }, section_of_leg(k));
            }
            if k + 1 < legs && turn[k + 1] > 1e-9 {
                let next = dir(k + 1);
                let inward = (next - t * t.dot(&next)).normalize();
                let arc = Piece::Arc {
                    center: b + inward * radius,
                    inward,
                    along: t,
                    radius,
                    angle: turn[k + 1],
                };
                if rest_at(k + 1) {
                    d.marks.push(d.length() + arc.length() / 2.0);
                }
                d.push(arc, section_of_leg(k));
            } else if k + 1 < legs && rest_at(k + 1) {
                d.marks.push(d.length());
            }
        }
        Ok(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rounded_corner_is_a_quarter_circle_tangent_to_both_legs() {
        let w = [
            Vector3::zeros(),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(1.0, 1.0, 0.0),
        ];
        let d = Drawing::polyline(&w, 0.25, vec!["all".into()], |_| 0, |_| true).unwrap();
        // Two legs of 0.75 and a quarter circle of radius 0.25.
        let expected = 1.5 + std::f64::consts::FRAC_PI_2 * 0.25;
        assert!((d.length() - expected).abs() < 1e-12);
        let (p, t, _) = d.at(0.75 + std::f64::consts::FRAC_PI_4 * 0.25);
        let center = Vector3::new(0.75, 0.25, 0.0);
        assert!(((p - center).norm() - 0.25).abs() < 1e-12);
        assert!(t.dot(&(p - center)).abs() < 1e-12);
        let (end, t_end, _) = d.at(d.length());
        assert!((end - w[2]).norm() < 1e-12 && (t_end - Vector3::y()).norm() < 1e-12);
        assert_eq!(d.marks.len(), 1);
        // Past the end: straight on.
        let (beyond, _, _) = d.at(d.length() + 0.1);
        assert!((beyond - Vector3::new(1.0, 1.1, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn corners_too_large_for_their_legs_are_refused() {
        let w = [
            Vector3::zeros(),
            Vector3::new(0.01, 0.0, 0.0),
            Vector3::new(0.01, 0.01, 0.0),
        ];
        let e = Drawing::polyline(&w, 0.05, vec!["all".into()], |_| 0, |_| true).unwrap_err();
        assert!(e.to_string().contains("waypoint 0 to 1"), "{e}");
    }
}
