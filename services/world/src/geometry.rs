//! Plane geometry: points, poses, and the distance from a circle to a rectangle (a vehicle's
//! footprint).

use std::ops::{Add, Mul, Sub};

/// A point or vector in the course's plane, in metres.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vec2 {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
}

impl Vec2 {
    /// (x, y).
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    /// Dot product.
    pub fn dot(self, o: Vec2) -> f64 {
        self.x * o.x + self.y * o.y
    }

    /// z of the cross product (positive when `o` is to the left of `self`).
    pub fn cross(self, o: Vec2) -> f64 {
        self.x * o.y - self.y * o.x
    }

    /// Euclidean length.
    pub fn norm(self) -> f64 {
        self.x.hypot(self.y)
    }

    /// The unit vector at `heading` (counterclockwise from +x).
    pub fn from_heading(heading: f64) -> Self {
        Self::new(heading.cos(), heading.sin())
    }
}

impl Add for Vec2 {
    type Output = Vec2;
    fn add(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }
}

impl Sub for Vec2 {
    type Output = Vec2;
    fn sub(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }
}

impl Mul<f64> for Vec2 {
    type Output = Vec2;
    fn mul(self, k: f64) -> Vec2 {
        Vec2::new(self.x * k, self.y * k)
    }
}

/// A position and a heading (rad, counterclockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Heading ψ, rad.
    pub heading: f64,
}

impl Pose {
    /// The position.
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }

    /// Unit vector along the heading.
    pub fn forward(&self) -> Vec2 {
        Vec2::from_heading(self.heading)
    }

    /// Unit vector to the left of the heading.
    pub fn left(&self) -> Vec2 {
        let f = self.forward();
        Vec2::new(-f.y, f.x)
    }
}

/// A rectangle: centre, heading of its long axis, length and width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Centre and heading of the long axis.
    pub pose: Pose,
    /// Extent along the heading.
    pub length_m: f64,
    /// Extent across the heading.
    pub width_m: f64,
}

impl Rect {
    /// Distance from the point `p` to the rectangle (0 inside it).
    pub fn distance_to(&self, p: Vec2) -> f64 {
        let d = p - self.pose.position();
        let along = self.pose.forward().dot(d).abs() - 0.5 * self.length_m;
        let across = self.pose.left().dot(d).abs() - 0.5 * self.width_m;
        along.max(0.0).hypot(across.max(0.0))
    }

    /// The four corners, counterclockwise from front left.
    pub fn corners(&self) -> [Vec2; 4] {
        let c = self.pose.position();
        let f = self.pose.forward() * (0.5 * self.length_m);
        let l = self.pose.left() * (0.5 * self.width_m);
        [c + f + l, c - f + l, c - f - l, c + f - l]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rectangles_distance_is_zero_inside_and_euclidean_outside() {
        let r = Rect {
            pose: Pose {
                x: 1.0,
                y: 2.0,
                heading: std::f64::consts::FRAC_PI_2,
            },
            length_m: 4.0,
            width_m: 2.0,
        };
        assert_eq!(r.distance_to(Vec2::new(1.0, 2.0)), 0.0);
        // 3 m to the side of the long axis (heading +y): 3 − 1 = 2 m.
        assert!((r.distance_to(Vec2::new(4.0, 2.0)) - 2.0).abs() < 1e-12);
        // Beyond the front corner (1 + 1, 2 + 2) by (3, 4): 5 m.
        assert!((r.distance_to(Vec2::new(5.0, 8.0)) - 5.0).abs() < 1e-12);
    }
}
