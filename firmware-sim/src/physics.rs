//! The subset of Chipmunk 7.0.3 (as bundled by pymunk 6.11.1) that Push-T uses, ported operation
//! for operation in `f64`: one kinematic circle (the pusher), one dynamic body with two boxes (the
//! T), four static wall segments; GJK/EPA narrow phase with `ContactPoints` clipping for
//! circle–poly and segment–poly, the arbiter cache (contact-hash warm starting, persistence of 3
//! steps, no warm start on a first contact), `cpArbiterPreStep` (slop 0.1f, bias (float)0.9^60),
//! damping 0 and 10 sequential-impulse iterations. Friction and elasticity are 0 everywhere, so the
//! tangential impulse is always zero and is not computed.
//!
//! What is not reproduced: Chipmunk's BBTree broad phase. Pairs are visited in a fixed order
//! (agent–bar, agent–stem, then wall *i* × {bar, stem}); the BBTree order differs from step to
//! step in the reference, which only matters when several arbiters are active at once.

use crate::geom::{
    AGENT_RADIUS, BAR, BLOCK_COG, BLOCK_MASS, BLOCK_MOMENT, DT, STEM, WALLS, WALL_RADIUS,
};
use crate::vec2::{fclamp, fclamp01, fmax, fmin, v2, Transform, V2};

/// `collision_slop` (the float literal 0.1f, widened).
pub const COLLISION_SLOP: f64 = 0.1f32 as f64;
/// `collision_bias` ((float)0.9 raised to 60, in double).
pub fn collision_bias() -> f64 {
    (0.9f32 as f64).powf(60.0)
}
/// Solver iterations (Chipmunk default).
pub const ITERATIONS: usize = 10;
/// Steps an unused arbiter is kept.
pub const COLLISION_PERSISTENCE: u64 = 3;

const HASH_COEF: u64 = 3_344_921_057;
#[inline]
fn hash_pair(a: u64, b: u64) -> u64 {
    a.wrapping_mul(HASH_COEF) ^ b.wrapping_mul(HASH_COEF)
}

/// Shape ids (Chipmunk `hashid`, in the order gym-pusht adds the shapes).
pub const WALL_IDS: [u64; 4] = [0, 1, 2, 3];
pub const AGENT_ID: u64 = 4;
pub const BAR_ID: u64 = 5;
pub const STEM_ID: u64 = 6;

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
    fn new(m_inv: f64, i_inv: f64, cog: V2) -> Body {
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
    fn update_position(&mut self, dt: f64) {
        self.p = self.p.plus(self.v.plus(self.v_bias).scale(dt));
        self.a += (self.w + self.w_bias) * dt;
        self.set_transform();
        self.v_bias = V2::ZERO;
        self.w_bias = 0.0;
    }
}

#[derive(Clone, Copy, Debug)]
struct Plane {
    v0: V2,
    n: V2,
}

/// A box of the T in world coordinates (cached, as `cpPolyShape` planes).
#[derive(Clone, Copy, Debug)]
struct Poly {
    hashid: u64,
    local: [Plane; 4],
    world: [Plane; 4],
    bb: [f64; 4],
}

impl Poly {
    fn new(hashid: u64, verts: &[V2; 4]) -> Poly {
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
    fn update(&mut self, t: &Transform) {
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
    fn support_index(&self, n: V2) -> usize {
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
struct Segment {
    hashid: u64,
    ta: V2,
    tb: V2,
    tn: V2,
    r: f64,
    bb: [f64; 4],
}

impl Segment {
    fn new(hashid: u64, a: V2, b: V2, r: f64) -> Segment {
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
enum ShapeA {
    Circle { c: V2, r: f64 },
    Segment(Segment),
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

fn bb_center(bb: [f64; 4]) -> V2 {
    v2(bb[0], bb[1]).lerp(v2(bb[2], bb[3]), 0.5)
}

fn bb_intersects(a: [f64; 4], b: [f64; 4]) -> bool {
    a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3]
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

/// One contact point of an arbiter.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Contact {
    /// Offsets from body A's and body B's CoG.
    pub r1: V2,
    pub r2: V2,
    pub n_mass: f64,
    pub bias: f64,
    pub j_bias: f64,
    pub jn_acc: f64,
    pub hash: u64,
}

/// Narrow-phase result: normal (A → B) and up to two contacts with absolute points.
#[derive(Clone, Copy, Debug, Default)]
struct CollisionInfo {
    n: V2,
    count: usize,
    p1: [V2; 2],
    p2: [V2; 2],
    hash: [u64; 2],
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

fn collide(a: &ShapeA, b: &Poly, id: &mut u32) -> CollisionInfo {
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

/// Arbiter state (`CP_ARBITER_STATE_*`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArbiterState {
    FirstCollision,
    Normal,
    Cached,
}

/// Which pair an arbiter belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PairKind {
    /// Agent circle vs block shape (0 = bar, 1 = stem).
    Agent(usize),
    /// Wall segment i vs block shape.
    Wall(usize, usize),
}

impl PairKind {
    /// Names as the golden data writes them: (shape A, shape B).
    pub fn names(&self) -> (&'static str, &'static str) {
        const S: [&str; 2] = ["bar", "stem"];
        const W: [&str; 4] = ["wall0", "wall1", "wall2", "wall3"];
        match *self {
            PairKind::Agent(s) => ("agent", S[s]),
            PairKind::Wall(w, s) => (W[w], S[s]),
        }
    }
}

/// A persistent contact pair (`cpArbiter`).
#[derive(Clone, Copy, Debug)]
pub struct Arbiter {
    pub kind: PairKind,
    pub state: ArbiterState,
    pub stamp: u64,
    pub n: V2,
    pub count: usize,
    pub contacts: [Contact; 2],
    /// Alive in the cache (false once freed after the persistence window).
    pub alive: bool,
}

/// The pair order used in place of the BBTree traversal.
pub const PAIRS: [PairKind; 10] = [
    PairKind::Agent(0),
    PairKind::Agent(1),
    PairKind::Wall(0, 0),
    PairKind::Wall(0, 1),
    PairKind::Wall(1, 0),
    PairKind::Wall(1, 1),
    PairKind::Wall(2, 0),
    PairKind::Wall(2, 1),
    PairKind::Wall(3, 0),
    PairKind::Wall(3, 1),
];

/// The Push-T space: agent (kinematic), block (dynamic), walls (static).
#[derive(Clone, Debug)]
pub struct Space {
    pub agent: Body,
    pub block: Body,
    polys: [Poly; 2],
    walls: [Segment; 4],
    /// GJK cached feature ids per pair (in `PAIRS` order).
    gjk_ids: [u32; 10],
    /// Arbiter cache per pair (in `PAIRS` order).
    arbiters: [Option<Arbiter>; 10],
    /// Indices into `arbiters` of the ones solved in the last step, in solver order.
    active: [usize; 10],
    n_active: usize,
    pub stamp: u64,
    pub curr_dt: f64,
    bias_coef: f64,
    /// Contact points counted by the post-solve callback in the last `step`.
    pub last_contact_points: usize,
}

impl Default for Space {
    fn default() -> Self {
        Self::new()
    }
}

impl Space {
    /// A fresh space as gym-pusht's `_setup` builds it (agent at (256,400), block at (256,300)).
    pub fn new() -> Space {
        let agent = Body::new(0.0, 0.0, V2::ZERO);
        let block = Body::new(1.0 / BLOCK_MASS, 1.0 / BLOCK_MOMENT, V2::ZERO);
        let walls = [
            Segment::new(WALL_IDS[0], WALLS[0].0, WALLS[0].1, WALL_RADIUS),
            Segment::new(WALL_IDS[1], WALLS[1].0, WALLS[1].1, WALL_RADIUS),
            Segment::new(WALL_IDS[2], WALLS[2].0, WALLS[2].1, WALL_RADIUS),
            Segment::new(WALL_IDS[3], WALLS[3].0, WALLS[3].1, WALL_RADIUS),
        ];
        let mut s = Space {
            agent,
            block,
            polys: [Poly::new(BAR_ID, &BAR), Poly::new(STEM_ID, &STEM)],
            walls,
            gjk_ids: [0; 10],
            arbiters: [None; 10],
            active: [0; 10],
            n_active: 0,
            stamp: 0,
            curr_dt: 0.0,
            bias_coef: 1.0 - collision_bias().powf(DT),
            last_contact_points: 0,
        };
        s.agent.set_position(v2(256.0, 400.0));
        // add_tee: angle 0, position (256, 300), then the CoG is set (which leaves the transform).
        s.block.set_angle(0.0);
        s.block.set_position(v2(256.0, 300.0));
        s.block.cog = BLOCK_COG;
        s
    }

    /// Forget every contact, cached impulse, bias velocity and GJK cache (a space that has
    /// stepped before, `curr_dt` = dt, but carries no hidden state).
    pub fn clear_hidden_state(&mut self) {
        self.arbiters = [None; 10];
        self.gjk_ids = [0; 10];
        self.n_active = 0;
        self.block.v_bias = V2::ZERO;
        self.block.w_bias = 0.0;
        self.curr_dt = DT;
    }

    /// The arbiters solved in the last step, in solver order.
    pub fn active_arbiters(&self) -> impl Iterator<Item = &Arbiter> {
        self.active[..self.n_active]
            .iter()
            .filter_map(move |&i| self.arbiters[i].as_ref())
    }

    /// Contact-dash segments as `cpSpaceDebugDraw` emits them: for each solved arbiter and each
    /// contact, (p1 − 2n, p2 + 2n).
    pub fn contact_segments(&self, out: &mut Vec<[f64; 4]>) {
        out.clear();
        for arb in self.active_arbiters() {
            let body_a_p = match arb.kind {
                PairKind::Agent(_) => self.agent.p,
                PairKind::Wall(..) => V2::ZERO,
            };
            for c in &arb.contacts[..arb.count] {
                let p1 = body_a_p.plus(c.r1);
                let p2 = self.block.p.plus(c.r2);
                let a = p1.plus(arb.n.scale(-2.0));
                let b = p2.plus(arb.n.scale(2.0));
                out.push([a.x, a.y, b.x, b.y]);
            }
        }
    }

    fn update_shapes(&mut self) {
        let t = self.block.transform;
        for p in self.polys.iter_mut() {
            p.update(&t);
        }
    }

    fn shape_a(&self, kind: PairKind) -> ShapeA {
        match kind {
            PairKind::Agent(_) => ShapeA::Circle {
                c: self.agent.transform.point(V2::ZERO),
                r: AGENT_RADIUS,
            },
            PairKind::Wall(w, _) => ShapeA::Segment(self.walls[w]),
        }
    }

    /// `cpSpaceStep(dt)`.
    pub fn step(&mut self, dt: f64) {
        self.stamp += 1;
        let prev_dt = self.curr_dt;
        self.curr_dt = dt;
        for k in 0..self.n_active {
            if let Some(a) = self.arbiters[self.active[k]].as_mut() {
                a.state = ArbiterState::Normal;
            }
        }
        self.n_active = 0;

        // Integrate positions (the kinematic agent too; its bias velocity is always 0).
        self.agent.update_position(dt);
        self.block.update_position(dt);
        self.update_shapes();

        // Narrow phase over the fixed pair order.
        for (k, kind) in PAIRS.iter().enumerate() {
            let shape_b = match kind {
                PairKind::Agent(s) | PairKind::Wall(_, s) => *s,
            };
            let sa = self.shape_a(*kind);
            let bb_a = match &sa {
                ShapeA::Circle { c, r } => [c.x - r, c.y - r, c.x + r, c.y + r],
                ShapeA::Segment(s) => s.bb,
            };
            if !bb_intersects(bb_a, self.polys[shape_b].bb) {
                continue;
            }
            let info = collide(&sa, &self.polys[shape_b], &mut self.gjk_ids[k]);
            if info.count == 0 {
                continue;
            }
            let body_a_p = match kind {
                PairKind::Agent(_) => self.agent.p,
                PairKind::Wall(..) => V2::ZERO,
            };
            let mut contacts = [Contact::default(); 2];
            for (i, c) in contacts[..info.count].iter_mut().enumerate() {
                c.r1 = info.p1[i].minus(body_a_p);
                c.r2 = info.p2[i].minus(self.block.p);
                c.hash = info.hash[i];
                c.jn_acc = 0.0;
            }
            let arb = self.arbiters[k].get_or_insert(Arbiter {
                kind: *kind,
                state: ArbiterState::FirstCollision,
                stamp: 0,
                n: V2::ZERO,
                count: 0,
                contacts: [Contact::default(); 2],
                alive: true,
            });
            for c in contacts[..info.count].iter_mut() {
                for old in &arb.contacts[..arb.count] {
                    if c.hash == old.hash {
                        c.jn_acc = old.jn_acc;
                    }
                }
            }
            arb.contacts = contacts;
            arb.count = info.count;
            arb.n = info.n;
            if arb.state == ArbiterState::Cached {
                arb.state = ArbiterState::FirstCollision;
            }
            arb.stamp = self.stamp;
            self.active[self.n_active] = k;
            self.n_active += 1;
        }

        // Cache filter: mark unused arbiters cached, free them after the persistence window.
        for slot in self.arbiters.iter_mut() {
            if let Some(arb) = slot {
                let ticks = self.stamp - arb.stamp;
                if ticks >= 1 && arb.state != ArbiterState::Cached {
                    arb.state = ArbiterState::Cached;
                }
                if ticks >= COLLISION_PERSISTENCE {
                    *slot = None;
                }
            }
        }

        // Pre-step.
        let slop = COLLISION_SLOP;
        let bias = self.bias_coef;
        for idx in 0..self.n_active {
            let k = self.active[idx];
            let (a_p, a_m_inv, a_i_inv) = match PAIRS[k] {
                PairKind::Agent(_) => (self.agent.p, self.agent.m_inv, self.agent.i_inv),
                PairKind::Wall(..) => (V2::ZERO, 0.0, 0.0),
            };
            let b = self.block;
            let arb = self.arbiters[k].as_mut().expect("active arbiter");
            let n = arb.n;
            let body_delta = b.p.minus(a_p);
            for c in arb.contacts[..arb.count].iter_mut() {
                let rcn1 = c.r1.cross(n);
                let rcn2 = c.r2.cross(n);
                let kk = (a_m_inv + a_i_inv * rcn1 * rcn1) + (b.m_inv + b.i_inv * rcn2 * rcn2);
                c.n_mass = 1.0 / kk;
                let dist = c.r2.minus(c.r1).plus(body_delta).dot(n);
                c.bias = -bias * fmin(0.0, dist + slop) / dt;
                c.j_bias = 0.0;
            }
        }

        // Velocities: damping 0 ⇒ the block's velocity is wiped (v·0 + 0).
        self.block.v = self.block.v.scale(0.0).plus(V2::ZERO.scale(dt));
        self.block.w = self.block.w * 0.0 + 0.0 * self.block.i_inv * dt;

        // Warm start.
        let dt_coef = if prev_dt == 0.0 { 0.0 } else { dt / prev_dt };
        for idx in 0..self.n_active {
            let k = self.active[idx];
            let arb = self.arbiters[k].expect("active arbiter");
            if arb.state == ArbiterState::FirstCollision {
                continue;
            }
            for c in &arb.contacts[..arb.count] {
                let j = arb.n.rotate(v2(c.jn_acc, 0.0)).scale(dt_coef);
                self.apply_impulse(PAIRS[k], c.r1, c.r2, j);
            }
        }

        // Sequential impulses.
        for _ in 0..ITERATIONS {
            for idx in 0..self.n_active {
                let k = self.active[idx];
                let kind = PAIRS[k];
                let (a_v, a_w) = match kind {
                    PairKind::Agent(_) => (self.agent.v, self.agent.w),
                    PairKind::Wall(..) => (V2::ZERO, 0.0),
                };
                let mut arb = self.arbiters[k].expect("active arbiter");
                let n = arb.n;
                for c in arb.contacts[..arb.count].iter_mut() {
                    let b = &self.block;
                    let vb1 = V2::ZERO.plus(c.r1.perp().scale(0.0));
                    let vb2 = b.v_bias.plus(c.r2.perp().scale(b.w_bias));
                    let v1_sum = a_v.plus(c.r1.perp().scale(a_w));
                    let v2_sum = b.v.plus(c.r2.perp().scale(b.w));
                    let vr = v2_sum.minus(v1_sum).plus(V2::ZERO);
                    let vbn = vb2.minus(vb1).dot(n);
                    let vrn = vr.dot(n);
                    let jbn = (c.bias - vbn) * c.n_mass;
                    let jbn_old = c.j_bias;
                    c.j_bias = fmax(jbn_old + jbn, 0.0);
                    let bounce = 0.0;
                    let jn = -(bounce + vrn) * c.n_mass;
                    let jn_old = c.jn_acc;
                    c.jn_acc = fmax(jn_old + jn, 0.0);
                    let jb = n.scale(c.j_bias - jbn_old);
                    let blk = &mut self.block;
                    blk.v_bias = blk.v_bias.plus(jb.scale(blk.m_inv));
                    blk.w_bias += blk.i_inv * c.r2.cross(jb);
                    let j = n.rotate(v2(c.jn_acc - jn_old, 0.0));
                    blk.v = blk.v.plus(j.scale(blk.m_inv));
                    blk.w += blk.i_inv * c.r2.cross(j);
                }
                self.arbiters[k] = Some(arb);
            }
        }

        self.last_contact_points = self.active_arbiters().map(|a| a.count).sum();
    }

    fn apply_impulse(&mut self, _kind: PairKind, _r1: V2, r2: V2, j: V2) {
        // Body A (agent or static) has infinite mass: only the block moves.
        let b = &mut self.block;
        b.v = b.v.plus(j.scale(b.m_inv));
        b.w += b.i_inv * r2.cross(j);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constants() {
        assert_eq!(COLLISION_SLOP, 0.10000000149011612);
        assert!((collision_bias() - 0.0017970074436457143).abs() < 1e-18);
        let s = Space::new();
        assert!((s.bias_coef - 0.061259621561307376).abs() < 1e-16);
    }

    #[test]
    fn resting_block_stays() {
        let mut s = Space::new();
        s.agent.set_position(v2(50.0, 50.0));
        // The first step rebuilds the transform with the CoG set by `add_tee` (as Chipmunk does).
        s.step(DT);
        let before = s.block.position();
        for _ in 0..10 {
            s.step(DT);
        }
        assert_eq!(s.block.position(), before);
    }
}
