//! The narrow phase (`cpCollision.c`): GJK with the cached feature ids, EPA for penetrating
//! pairs, and `ContactPoints` clipping of the supporting edges into at most two contacts with
//! their feature hashes, for circle–poly and segment–poly pairs.

use super::shapes::{bb_center, Poly, Segment, ShapeA};
use crate::vec2::{fclamp, fclamp01, fmax, V2};

const HASH_COEF: u64 = 3_344_921_057;
#[inline]
fn hash_pair(a: u64, b: u64) -> u64 {
    a.wrapping_mul(HASH_COEF) ^ b.wrapping_mul(HASH_COEF)
}

#[derive(Clone, Copy, Debug)]
struct SupportPoint {
    p: V2,
    index: u32,
}

#[derive(Clone, Copy, Debug)]
struct MinkowskiPoint {
    a: V2,
    b: V2,
    ab: V2,
    id: u32,
}

fn mink(a: SupportPoint, b: SupportPoint) -> MinkowskiPoint {
    MinkowskiPoint {
        a: a.p,
        b: b.p,
        ab: b.p.minus(a.p),
        id: ((a.index & 0xFF) << 8) | (b.index & 0xFF),
    }
}

#[derive(Clone, Copy, Debug)]
struct ClosestPoints {
    a: V2,
    b: V2,
    n: V2,
    d: f64,
    id: u32,
}

struct Ctx<'a> {
    a: &'a ShapeA,
    b: &'a Poly,
}

impl Ctx<'_> {
    fn support_a(&self, n: V2) -> SupportPoint {
        match self.a {
            ShapeA::Circle { c, .. } => SupportPoint { p: *c, index: 0 },
            ShapeA::Segment(s) => {
                if s.ta.dot(n) > s.tb.dot(n) {
                    SupportPoint { p: s.ta, index: 0 }
                } else {
                    SupportPoint { p: s.tb, index: 1 }
                }
            }
        }
    }
    fn support_b(&self, n: V2) -> SupportPoint {
        let i = self.b.support_index(n);
        SupportPoint {
            p: self.b.world[i].v0,
            index: i as u32,
        }
    }
    fn support(&self, n: V2) -> MinkowskiPoint {
        mink(self.support_a(n.negate()), self.support_b(n))
    }
    fn shape_point_a(&self, i: u32) -> SupportPoint {
        match self.a {
            ShapeA::Circle { c, .. } => SupportPoint { p: *c, index: 0 },
            ShapeA::Segment(s) => SupportPoint {
                p: if i == 0 { s.ta } else { s.tb },
                index: i,
            },
        }
    }
    fn shape_point_b(&self, i: u32) -> SupportPoint {
        let idx = if (i as usize) < 4 { i } else { 0 };
        SupportPoint {
            p: self.b.world[idx as usize].v0,
            index: idx,
        }
    }
    fn bb_a(&self) -> [f64; 4] {
        match self.a {
            ShapeA::Circle { c, r } => [c.x - r, c.y - r, c.x + r, c.y + r],
            ShapeA::Segment(s) => s.bb,
        }
    }
}

fn check_point_greater(a: V2, b: V2, c: V2) -> bool {
    (b.y - a.y) * (a.x + b.x - 2.0 * c.x) > (b.x - a.x) * (a.y + b.y - 2.0 * c.y)
}

fn check_axis(v0: V2, v1: V2, p: V2, n: V2) -> bool {
    p.dot(n) <= fmax(v0.dot(n), v1.dot(n))
}

fn closest_t(a: V2, b: V2) -> f64 {
    let delta = b.minus(a);
    let d2 = delta.length_sq();
    if d2 != 0.0 {
        -fclamp(delta.dot(a.plus(b)) / d2, -1.0, 1.0)
    } else {
        0.0
    }
}

fn lerp_t(a: V2, b: V2, t: f64) -> V2 {
    let ht = 0.5 * t;
    a.scale(0.5 - ht).plus(b.scale(0.5 + ht))
}

fn closest_points_new(v0: MinkowskiPoint, v1: MinkowskiPoint) -> ClosestPoints {
    let t = closest_t(v0.ab, v1.ab);
    let p = lerp_t(v0.ab, v1.ab, t);
    let pa = lerp_t(v0.a, v1.a, t);
    let pb = lerp_t(v0.b, v1.b, t);
    let id = ((v0.id & 0xFFFF) << 16) | (v1.id & 0xFFFF);
    let delta = v1.ab.minus(v0.ab);
    let n = delta.rperp().normalize();
    let d = n.dot(p);
    if d <= 0.0 || (-1.0 < t && t < 1.0) {
        ClosestPoints {
            a: pa,
            b: pb,
            n,
            d,
            id,
        }
    } else {
        let d2 = p.length();
        let n2 = p.scale(1.0 / (d2 + f64::MIN_POSITIVE));
        ClosestPoints {
            a: pa,
            b: pb,
            n: n2,
            d: d2,
            id,
        }
    }
}

fn closest_dist(v0: V2, v1: V2) -> f64 {
    lerp_t(v0, v1, closest_t(v0, v1)).length_sq()
}

const MAX_GJK_ITERATIONS: u32 = 30;
const MAX_EPA_ITERATIONS: u32 = 30;
const EPA_CAP: usize = 48;

fn epa(ctx: &Ctx, v0: MinkowskiPoint, v1: MinkowskiPoint, v2_: MinkowskiPoint) -> ClosestPoints {
    let mut hull = [v0; EPA_CAP];
    hull[1] = v1;
    hull[2] = v2_;
    let mut count = 3usize;
    let mut hull2 = [v0; EPA_CAP];
    let mut iteration = 1;
    loop {
        let mut mini = 0;
        let mut min_dist = f64::INFINITY;
        let mut i = count - 1;
        for j in 0..count {
            let d = closest_dist(hull[i].ab, hull[j].ab);
            if d < min_dist {
                min_dist = d;
                mini = i;
            }
            i = j;
        }
        let e0 = hull[mini];
        let e1 = hull[(mini + 1) % count];
        let p = ctx.support(e1.ab.minus(e0.ab).perp());
        let duplicate = p.id == e0.id || p.id == e1.id;
        if !duplicate
            && check_point_greater(e0.ab, e1.ab, p.ab)
            && iteration < MAX_EPA_ITERATIONS
            && count + 1 < EPA_CAP
        {
            let mut count2 = 1;
            hull2[0] = p;
            for k in 0..count {
                let index = (mini + 1 + k) % count;
                let h0 = hull2[count2 - 1].ab;
                let h1 = hull[index].ab;
                let h2 = if k + 1 < count {
                    hull[(index + 1) % count].ab
                } else {
                    p.ab
                };
                if check_point_greater(h0, h2, h1) {
                    hull2[count2] = hull[index];
                    count2 += 1;
                }
            }
            core::mem::swap(&mut hull, &mut hull2);
            count = count2;
            iteration += 1;
        } else {
            return closest_points_new(e0, e1);
        }
    }
}

fn gjk_recurse(ctx: &Ctx, mut v0: MinkowskiPoint, mut v1: MinkowskiPoint) -> ClosestPoints {
    let mut iteration = 1;
    loop {
        if iteration > MAX_GJK_ITERATIONS {
            return closest_points_new(v0, v1);
        }
        if check_point_greater(v1.ab, v0.ab, V2::ZERO) {
            core::mem::swap(&mut v0, &mut v1);
            continue;
        }
        let t = closest_t(v0.ab, v1.ab);
        let n = if -1.0 < t && t < 1.0 {
            v1.ab.minus(v0.ab).perp()
        } else {
            lerp_t(v0.ab, v1.ab, t).negate()
        };
        let p = ctx.support(n);
        if check_point_greater(p.ab, v0.ab, V2::ZERO) && check_point_greater(v1.ab, p.ab, V2::ZERO)
        {
            return epa(ctx, v0, p, v1);
        } else if check_axis(v0.ab, v1.ab, p.ab, n) {
            return closest_points_new(v0, v1);
        } else if closest_dist(v0.ab, p.ab) < closest_dist(p.ab, v1.ab) {
            v1 = p;
        } else {
            v0 = p;
        }
        iteration += 1;
    }
}

fn gjk(ctx: &Ctx, id: &mut u32) -> ClosestPoints {
    let (v0, v1) = if *id != 0 {
        (
            mink(
                ctx.shape_point_a((*id >> 24) & 0xFF),
                ctx.shape_point_b((*id >> 16) & 0xFF),
            ),
            mink(
                ctx.shape_point_a((*id >> 8) & 0xFF),
                ctx.shape_point_b(*id & 0xFF),
            ),
        )
    } else {
        let axis = bb_center(ctx.bb_a()).minus(bb_center(ctx.b.bb)).perp();
        (ctx.support(axis), ctx.support(axis.negate()))
    };
    let pts = gjk_recurse(ctx, v0, v1);
    *id = pts.id;
    pts
}

#[derive(Clone, Copy, Debug)]
struct EdgePoint {
    p: V2,
    hash: u64,
}

#[derive(Clone, Copy, Debug)]
struct Edge {
    a: EdgePoint,
    b: EdgePoint,
    r: f64,
}

fn support_edge_poly(poly: &Poly, n: V2) -> Edge {
    let i1 = poly.support_index(n);
    let i0 = (i1 + 3) % 4;
    let i2 = (i1 + 1) % 4;
    let pl = &poly.world;
    let h = poly.hashid;
    if n.dot(pl[i1].n) > n.dot(pl[i2].n) {
        Edge {
            a: EdgePoint {
                p: pl[i0].v0,
                hash: hash_pair(h, i0 as u64),
            },
            b: EdgePoint {
                p: pl[i1].v0,
                hash: hash_pair(h, i1 as u64),
            },
            r: 0.0,
        }
    } else {
        Edge {
            a: EdgePoint {
                p: pl[i1].v0,
                hash: hash_pair(h, i1 as u64),
            },
            b: EdgePoint {
                p: pl[i2].v0,
                hash: hash_pair(h, i2 as u64),
            },
            r: 0.0,
        }
    }
}

fn support_edge_segment(s: &Segment, n: V2) -> Edge {
    let ea = EdgePoint {
        p: s.ta,
        hash: hash_pair(s.hashid, 0),
    };
    let eb = EdgePoint {
        p: s.tb,
        hash: hash_pair(s.hashid, 1),
    };
    if s.tn.dot(n) > 0.0 {
        Edge {
            a: ea,
            b: eb,
            r: s.r,
        }
    } else {
        Edge {
            a: eb,
            b: ea,
            r: s.r,
        }
    }
}

/// Narrow-phase result: normal (A → B) and up to two contacts with absolute points.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct CollisionInfo {
    pub(super) n: V2,
    pub(super) count: usize,
    pub(super) p1: [V2; 2],
    pub(super) p2: [V2; 2],
    pub(super) hash: [u64; 2],
}

impl CollisionInfo {
    fn push(&mut self, p1: V2, p2: V2, hash: u64) {
        if self.count < 2 {
            self.p1[self.count] = p1;
            self.p2[self.count] = p2;
            self.hash[self.count] = hash;
            self.count += 1;
        }
    }
}

fn contact_points(e1: Edge, e2: Edge, pts: &ClosestPoints, info: &mut CollisionInfo) {
    let mindist = e1.r + e2.r;
    if pts.d <= mindist {
        let n = pts.n;
        info.n = n;
        let d_e1_a = e1.a.p.cross(n);
        let d_e1_b = e1.b.p.cross(n);
        let d_e2_a = e2.a.p.cross(n);
        let d_e2_b = e2.b.p.cross(n);
        let e1_denom = 1.0 / (d_e1_b - d_e1_a + f64::MIN_POSITIVE);
        let e2_denom = 1.0 / (d_e2_b - d_e2_a + f64::MIN_POSITIVE);
        {
            let p1 = n
                .scale(e1.r)
                .plus(e1.a.p.lerp(e1.b.p, fclamp01((d_e2_b - d_e1_a) * e1_denom)));
            let p2 = n
                .scale(-e2.r)
                .plus(e2.a.p.lerp(e2.b.p, fclamp01((d_e1_a - d_e2_a) * e2_denom)));
            let dist = p2.minus(p1).dot(n);
            if dist <= 0.0 {
                info.push(p1, p2, hash_pair(e1.a.hash, e2.b.hash));
            }
        }
        {
            let p1 = n
                .scale(e1.r)
                .plus(e1.a.p.lerp(e1.b.p, fclamp01((d_e2_a - d_e1_a) * e1_denom)));
            let p2 = n
                .scale(-e2.r)
                .plus(e2.a.p.lerp(e2.b.p, fclamp01((d_e1_b - d_e2_a) * e2_denom)));
            let dist = p2.minus(p1).dot(n);
            if dist <= 0.0 {
                info.push(p1, p2, hash_pair(e1.b.hash, e2.a.hash));
            }
        }
    }
}

pub(super) fn collide(a: &ShapeA, b: &Poly, id: &mut u32) -> CollisionInfo {
    let mut info = CollisionInfo::default();
    let ctx = Ctx { a, b };
    let pts = gjk(&ctx, id);
    match a {
        ShapeA::Circle { r, .. } => {
            if pts.d <= *r {
                let n = pts.n;
                info.n = n;
                info.push(pts.a.plus(n.scale(*r)), pts.b.plus(n.scale(-0.0)), 0);
            }
        }
        ShapeA::Segment(s) => {
            if pts.d - s.r - 0.0 <= 0.0 {
                contact_points(
                    support_edge_segment(s, pts.n),
                    support_edge_poly(b, pts.n.negate()),
                    &pts,
                    &mut info,
                );
            }
        }
    }
    info
}
