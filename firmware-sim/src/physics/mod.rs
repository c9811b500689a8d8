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

mod body;
mod narrow;
mod shapes;
mod space;

pub use body::Body;
pub use space::{
    collision_bias, Arbiter, ArbiterState, Contact, PairKind, Space, AGENT_ID, BAR_ID,
    COLLISION_PERSISTENCE, COLLISION_SLOP, ITERATIONS, PAIRS, STEM_ID, WALL_IDS,
};
