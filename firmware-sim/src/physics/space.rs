//! The Push-T space (`cpSpace`): the arbiter cache with warm starting, the fixed pair order in
//! place of the broad phase, `cpArbiterPreStep` and the sequential-impulse solver, and
//! Chipmunk's parameters as gym-pusht sets them.

use super::body::Body;
use super::narrow::collide;
use super::shapes::{bb_intersects, Poly, Segment, ShapeA};
use crate::geom::{
    AGENT_RADIUS, BAR, BLOCK_COG, BLOCK_MASS, BLOCK_MOMENT, DT, STEM, WALLS, WALL_RADIUS,
};
use crate::vec2::{fmax, fmin, v2, V2};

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

/// Shape ids (Chipmunk `hashid`, in the order gym-pusht adds the shapes).
pub const WALL_IDS: [u64; 4] = [0, 1, 2, 3];
pub const AGENT_ID: u64 = 4;
pub const BAR_ID: u64 = 5;
pub const STEM_ID: u64 = 6;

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
