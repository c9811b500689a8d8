//! A rigid body's state and its position update, as `cpBody` holds and integrates them.

use crate::vec2::{Transform, V2};

/// A rigid body's state as Chipmunk stores it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// World position of the centre of gravity (`body->p`).
    pub p: V2,
    pub v: V2,
    /// Angle in radians, not wrapped.
    pub a: f64,
    pub w: f64,
    pub v_bias: V2,
    pub w_bias: f64,
    pub m_inv: f64,
    pub i_inv: f64,
    pub cog: V2,
    pub transform: Transform,
}

impl Body {
    pub(super) fn new(m_inv: f64, i_inv: f64, cog: V2) -> Body {
        Body {
            p: V2::ZERO,
            v: V2::ZERO,
            a: 0.0,
            w: 0.0,
            v_bias: V2::ZERO,
            w_bias: 0.0,
            m_inv,
            i_inv,
            cog,
            transform: Transform::IDENTITY,
        }
    }
    fn set_transform(&mut self) {
        self.transform = Transform::for_body(self.p, self.a, self.cog);
    }
    /// `cpBodySetPosition` (moves the body origin to `pos` keeping the angle).
    pub fn set_position(&mut self, pos: V2) {
        self.p = self.transform.vect(self.cog).plus(pos);
        self.set_transform();
    }
    /// `cpBodySetAngle` (rotates about the CoG).
    pub fn set_angle(&mut self, a: f64) {
        self.a = a;
        self.set_transform();
    }
    /// Sets CoG position and angle directly.
    pub fn set_cog_pose(&mut self, p: V2, a: f64) {
        self.p = p;
        self.a = a;
        self.set_transform();
    }
    /// `cpBodyGetPosition`: the body origin in world coordinates.
    pub fn position(&self) -> V2 {
        self.transform.point(V2::ZERO)
    }
    pub(super) fn update_position(&mut self, dt: f64) {
        self.p = self.p.plus(self.v.plus(self.v_bias).scale(dt));
        self.a += (self.w + self.w_bias) * dt;
        self.set_transform();
        self.v_bias = V2::ZERO;
        self.w_bias = 0.0;
    }
}
