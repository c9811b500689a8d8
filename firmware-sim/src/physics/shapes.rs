//! The shapes of the Push-T space as Chipmunk caches them: the T's two boxes (`cpPolyShape`
//! planes in body and world coordinates), the wall segments (`cpSegmentShape`), the pusher
//! circle, and their bounding boxes.

use crate::vec2::{fmax, fmin, v2, Transform, V2};

#[derive(Clone, Copy, Debug)]
pub(super) struct Plane {
    pub(super) v0: V2,
    pub(super) n: V2,
}

/// A box of the T in world coordinates (cached, as `cpPolyShape` planes).
#[derive(Clone, Copy, Debug)]
pub(super) struct Poly {
    pub(super) hashid: u64,
    pub(super) local: [Plane; 4],
    pub(super) world: [Plane; 4],
    pub(super) bb: [f64; 4],
}

impl Poly {
    pub(super) fn new(hashid: u64, verts: &[V2; 4]) -> Poly {
        let mut local = [Plane {
            v0: V2::ZERO,
            n: V2::ZERO,
        }; 4];
        for i in 0..4 {
            let a = verts[(i + 3) % 4];
            let b = verts[i];
            local[i] = Plane {
                v0: b,
                n: b.minus(a).rperp().normalize(),
            };
        }
        Poly {
            hashid,
            local,
            world: local,
            bb: [0.0; 4],
        }
    }
    pub(super) fn update(&mut self, t: &Transform) {
        let (mut l, mut r, mut b, mut tp) =
            (f64::INFINITY, -f64::INFINITY, f64::INFINITY, -f64::INFINITY);
        for i in 0..4 {
            let v = t.point(self.local[i].v0);
            let n = t.vect(self.local[i].n);
            self.world[i] = Plane { v0: v, n };
            l = fmin(l, v.x);
            r = fmax(r, v.x);
            b = fmin(b, v.y);
            tp = fmax(tp, v.y);
        }
        self.bb = [l, b, r, tp];
    }
    pub(super) fn support_index(&self, n: V2) -> usize {
        let mut max = -f64::INFINITY;
        let mut idx = 0;
        for (i, p) in self.world.iter().enumerate() {
            let d = p.v0.dot(n);
            if d > max {
                max = d;
                idx = i;
            }
        }
        idx
    }
}

/// A static wall segment.
#[derive(Clone, Copy, Debug)]
pub(super) struct Segment {
    pub(super) hashid: u64,
    pub(super) ta: V2,
    pub(super) tb: V2,
    pub(super) tn: V2,
    pub(super) r: f64,
    pub(super) bb: [f64; 4],
}

impl Segment {
    pub(super) fn new(hashid: u64, a: V2, b: V2, r: f64) -> Segment {
        let n = b.minus(a).normalize().rperp();
        let t = Transform::IDENTITY;
        let ta = t.point(a);
        let tb = t.point(b);
        let tn = t.vect(n);
        let (l, rr) = if ta.x < tb.x {
            (ta.x, tb.x)
        } else {
            (tb.x, ta.x)
        };
        let (bo, tp) = if ta.y < tb.y {
            (ta.y, tb.y)
        } else {
            (tb.y, ta.y)
        };
        Segment {
            hashid,
            ta,
            tb,
            tn,
            r,
            bb: [l - r, bo - r, rr + r, tp + r],
        }
    }
}

/// Shape A of a pair: the pusher circle or a wall segment (Chipmunk sorts circle < segment < poly).
#[derive(Clone, Copy, Debug)]
pub(super) enum ShapeA {
    Circle { c: V2, r: f64 },
    Segment(Segment),
}

pub(super) fn bb_center(bb: [f64; 4]) -> V2 {
    v2(bb[0], bb[1]).lerp(v2(bb[2], bb[3]), 0.5)
}

pub(super) fn bb_intersects(a: [f64; 4], b: [f64; 4]) -> bool {
    a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3]
}
