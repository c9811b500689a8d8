//! The scripted, state-based mover of the golden data (used by the device loop, the MPC
//! expert's guide plan and `nc-report`): c = block centre of gravity, d = unit(c → (256, 256)),
//! q = c − 70d; target q while the pusher is more than 20 px from q, else c + 40d.

use crate::env::PushT;

/// The scripted mover's action.
pub fn scripted_action(env: &PushT) -> [f64; 2] {
    let b = env.body_state();
    let c = [b.block_cog_world.x, b.block_cog_world.y];
    let mut d = [256.0 - c[0], 256.0 - c[1]];
    let n = (d[0] * d[0] + d[1] * d[1]).sqrt() + 1e-9;
    d = [d[0] / n, d[1] / n];
    let q = [c[0] - 70.0 * d[0], c[1] - 70.0 * d[1]];
    let a = env.agent_pos();
    if ((a[0] - q[0]).powi(2) + (a[1] - q[1]).powi(2)).sqrt() > 20.0 {
        q
    } else {
        [c[0] + 40.0 * d[0], c[1] + 40.0 * d[1]]
    }
}
