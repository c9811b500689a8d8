//! Push-T world constants and geometry: the T block's two boxes (Chipmunk hull order), the goal
//! pose, world vertices from a pose, keypoints, and coverage by exact convex clipping.

use crate::vec2::{v2, Transform, V2};

/// Canvas size in pixels (world units).
pub const CANVAS: usize = 512;
/// Physics substep, seconds.
pub const DT: f64 = 0.01;
/// Substeps per control step (10 Hz control).
pub const SUBSTEPS: usize = 10;
/// PD gains of the pusher.
pub const K_P: f64 = 100.0;
pub const K_V: f64 = 20.0;
/// Pusher (agent) circle radius.
pub const AGENT_RADIUS: f64 = 15.0;
/// T block mass and moment (the moment is the bar's, counted twice: a gym-pusht bug kept on purpose).
pub const BLOCK_MASS: f64 = 1.0;
pub const BLOCK_MOMENT: f64 = 3000.0;
/// Block centre of gravity in body coordinates (mean of the two box centroids, not the true centroid).
pub const BLOCK_COG: V2 = v2(0.0, 45.0);
/// Bar box, Chipmunk's stored (hull) vertex order.
pub const BAR: [V2; 4] = [
    v2(-60.0, 0.0),
    v2(60.0, 0.0),
    v2(60.0, 30.0),
    v2(-60.0, 30.0),
];
/// Stem box, Chipmunk's stored (hull) vertex order.
pub const STEM: [V2; 4] = [
    v2(-15.0, 30.0),
    v2(15.0, 30.0),
    v2(15.0, 120.0),
    v2(-15.0, 120.0),
];
/// Block shapes in `_block_shapes` order: bar, stem.
pub const BLOCK_SHAPES: [[V2; 4]; 2] = [BAR, STEM];
/// Wall segments (static body), in the order gym-pusht adds them, and their radius.
pub const WALLS: [(V2, V2); 4] = [
    (v2(5.0, 506.0), v2(5.0, 5.0)),
    (v2(5.0, 5.0), v2(506.0, 5.0)),
    (v2(506.0, 5.0), v2(506.0, 506.0)),
    (v2(5.0, 506.0), v2(506.0, 506.0)),
];
pub const WALL_RADIUS: f64 = 2.0;
/// Goal pose (x, y, θ) of the block origin.
pub const GOAL_POSE: [f64; 3] = [256.0, 256.0, core::f64::consts::FRAC_PI_4];
/// Success threshold on coverage (strict `>`).
pub const SUCCESS_THRESHOLD: f64 = 0.95;
/// gymnasium TimeLimit of `gym_pusht/PushT-v0`.
pub const MAX_EPISODE_STEPS: u32 = 300;

/// The transform of gym-pusht's goal body (CoG at the origin, position then angle).
pub fn goal_transform() -> Transform {
    Transform::for_body(v2(GOAL_POSE[0], GOAL_POSE[1]), GOAL_POSE[2], V2::ZERO)
}

/// World vertices of both block shapes under a body transform (`local_to_world`).
pub fn world_shapes(t: &Transform) -> [[V2; 4]; 2] {
    let mut out = [[V2::ZERO; 4]; 2];
    for (o, s) in out.iter_mut().zip(BLOCK_SHAPES.iter()) {
        for (ov, sv) in o.iter_mut().zip(s.iter()) {
            *ov = t.point(*sv);
        }
    }
    out
}

/// The block transform from an observed pose: origin `pos` (cpBodyGetPosition) and angle.
pub fn block_transform_from_pose(pos: V2, angle: f64) -> Transform {
    let (s, c) = (angle.sin(), angle.cos());
    Transform {
        a: c,
        b: s,
        c: -s,
        d: c,
        tx: pos.x,
        ty: pos.y,
    }
}

/// `environment_state`: the 8 keypoints, `v.rotated(angle) + position` as gym-pusht computes them.
pub fn keypoints(pos: V2, angle: f64) -> [f64; 16] {
    let (c, s) = (angle.cos(), angle.sin());
    let mut out = [0.0; 16];
    let mut k = 0;
    for shape in BLOCK_SHAPES.iter() {
        for v in shape.iter() {
            out[k] = v.x * c - v.y * s + pos.x;
            out[k + 1] = v.x * s + v.y * c + pos.y;
            k += 2;
        }
    }
    out
}

/// Signed shoelace area of a polygon.
fn signed_area(p: &[V2]) -> f64 {
    let n = p.len();
    if n < 3 {
        return 0.0;
    }
    let mut s = 0.0;
    for i in 0..n {
        let a = p[i];
        let b = p[(i + 1) % n];
        s += a.x * b.y - b.x * a.y;
    }
    0.5 * s
}

/// Intersection of two convex polygons (Sutherland–Hodgman), written into `out`.
/// Both inputs may have either orientation.
fn clip_convex(subject: &[V2], clip: &[V2], out: &mut Vec<V2>, tmp: &mut Vec<V2>) {
    out.clear();
    out.extend_from_slice(subject);
    let orient = if signed_area(clip) >= 0.0 { 1.0 } else { -1.0 };
    let n = clip.len();
    for i in 0..n {
        let a = clip[i];
        let b = clip[(i + 1) % n];
        let e = b.minus(a);
        let side = |p: V2| orient * e.cross(p.minus(a));
        tmp.clear();
        let m = out.len();
        if m == 0 {
            return;
        }
        for j in 0..m {
            let p = out[j];
            let q = out[(j + 1) % m];
            let sp = side(p);
            let sq = side(q);
            if sp >= 0.0 {
                tmp.push(p);
            }
            if (sp >= 0.0) != (sq >= 0.0) {
                let t = sp / (sp - sq);
                tmp.push(p.plus(q.minus(p).scale(t)));
            }
        }
        core::mem::swap(out, tmp);
    }
}

/// Coverage = area(block ∩ goal) / area(goal), summed over the 4 convex pairs (the two boxes of
/// each T are interior-disjoint), as gym-pusht computes with shapely.
pub fn coverage_from_transform(t: &Transform) -> f64 {
    let block = world_shapes(t);
    let goal = world_shapes(&goal_transform());
    let mut out = Vec::with_capacity(16);
    let mut tmp = Vec::with_capacity(16);
    let mut inter = 0.0;
    for b in block.iter() {
        for g in goal.iter() {
            clip_convex(b, g, &mut out, &mut tmp);
            inter += signed_area(&out).abs();
        }
    }
    let goal_area: f64 = goal.iter().map(|g| signed_area(g).abs()).sum();
    inter / goal_area
}

/// Coverage of a block at observed origin `pos` and angle.
pub fn coverage(pos: V2, angle: f64) -> f64 {
    coverage_from_transform(&block_transform_from_pose(pos, angle))
}

/// gym-pusht reward: clip(coverage / 0.95, 0, 1).
pub fn reward(coverage: f64) -> f64 {
    (coverage / SUCCESS_THRESHOLD).clamp(0.0, 1.0)
}

/// gym-pusht success (= terminated): coverage > 0.95.
pub fn success(coverage: f64) -> bool {
    coverage > SUCCESS_THRESHOLD
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goal_area_and_full_coverage() {
        let g = goal_transform();
        let c = coverage_from_transform(&g);
        assert!((c - 1.0).abs() < 1e-12, "{c}");
        let far = block_transform_from_pose(v2(50.0, 50.0), 0.0);
        assert_eq!(coverage_from_transform(&far), 0.0);
    }
}
