//! The Push-T environment as gym-pusht 0.1.8 runs it: seeded reset (legacy state order plus one
//! physics substep), 10 Hz steps of 10 PD substeps, coverage, reward, success, the 300-step limit
//! and the four observation types.

use crate::geom::{
    self, coverage_from_transform, keypoints, DT, K_P, K_V, MAX_EPISODE_STEPS, SUBSTEPS,
};
use crate::np_random::Generator;
use crate::physics::Space;
use crate::render::{self, Frame512, Obs96};
use crate::vec2::{v2, V2};

/// The observable state of both bodies (what the golden data records after each step).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    pub agent_pos: V2,
    pub agent_vel: V2,
    /// Block origin (cpBodyGetPosition).
    pub block_pos: V2,
    /// Raw block angle (not wrapped).
    pub block_angle: f64,
    /// Block centre of gravity in world coordinates (Chipmunk's `p`).
    pub block_cog_world: V2,
    pub block_vel: V2,
    pub block_angvel: f64,
}

/// What `step` returns besides the observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInfo {
    pub coverage: f64,
    pub reward: f64,
    /// `coverage > 0.95` (gym-pusht's `terminated` and `is_success`).
    pub terminated: bool,
    /// The `gym.make` TimeLimit: true from the 300th step on.
    pub truncated: bool,
    /// gym-pusht's `n_contacts`: ceil(contact points summed over the 10 substeps / 1000).
    pub n_contacts: u32,
}

/// `obs_type="state"`: [agent_x, agent_y, block_x, block_y, block_angle mod 2π].
pub type StateObs = [f64; 5];

/// `obs_type="environment_state_agent_pos"`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvStateObs {
    pub environment_state: [f64; 16],
    pub agent_pos: [f64; 2],
}

/// The Push-T environment.
#[derive(Clone, Debug)]
pub struct PushT {
    pub space: Space,
    rng: Option<Generator>,
    /// Control steps taken since the last reset.
    pub elapsed_steps: u32,
    segs: Vec<[f64; 4]>,
}

impl Default for PushT {
    fn default() -> Self {
        Self::new()
    }
}

/// Python's `x % (2π)` for floats (result has the sign of the divisor).
pub fn py_mod_2pi(x: f64) -> f64 {
    let m = 2.0 * core::f64::consts::PI;
    let r = x % m;
    if r != 0.0 && (r < 0.0) != (m < 0.0) {
        r + m
    } else {
        r
    }
}

impl PushT {
    pub fn new() -> PushT {
        PushT {
            space: Space::new(),
            rng: None,
            elapsed_steps: 0,
            segs: Vec::with_capacity(8),
        }
    }

    /// The reset sample gym-pusht draws: [agent x, agent y, block x, block y, angle].
    pub fn sample_reset_state(rng: &mut Generator) -> [f64; 5] {
        let ax = rng.integers(50, 450) as f64;
        let ay = rng.integers(50, 450) as f64;
        let bx = rng.integers(100, 400) as f64;
        let by = rng.integers(100, 400) as f64;
        let th = rng.uniform(-core::f64::consts::PI, core::f64::consts::PI);
        [ax, ay, bx, by, th]
    }

    /// `reset(seed)`: a seed re-seeds the generator; `None` keeps it (a fixed seed 0 generator is
    /// made if there is none yet, where gymnasium would use OS entropy).
    pub fn reset(&mut self, seed: Option<u64>) -> StateObs {
        if let Some(s) = seed {
            self.rng = Some(Generator::from_seed(s as u128));
        }
        let rng = self.rng.get_or_insert_with(|| Generator::from_seed(0));
        let st = Self::sample_reset_state(rng);
        self.reset_to_state(st)
    }

    /// `reset(options={"reset_to_state": state})`: legacy order (position, then angle, about the
    /// CoG), then one physics substep.
    pub fn reset_to_state(&mut self, state: [f64; 5]) -> StateObs {
        self.space = Space::new();
        self.space.agent.set_position(v2(state[0], state[1]));
        self.space.block.set_position(v2(state[2], state[3]));
        self.space.block.set_angle(state[4]);
        self.space.step(DT);
        self.elapsed_steps = 0;
        self.state_obs()
    }

    /// Puts both bodies in a recorded state (velocities included) with no hidden solver state,
    /// as a space that has been stepping would be after forgetting its contacts.
    pub fn set_body_state(&mut self, s: &BodyState) {
        self.space.agent.set_position(s.agent_pos);
        self.space.agent.v = s.agent_vel;
        self.space
            .block
            .set_cog_pose(s.block_cog_world, s.block_angle);
        self.space.block.v = s.block_vel;
        self.space.block.w = s.block_angvel;
        self.space.clear_hidden_state();
    }

    /// The observable state of both bodies.
    pub fn body_state(&self) -> BodyState {
        let b = &self.space.block;
        BodyState {
            agent_pos: self.space.agent.position(),
            agent_vel: self.space.agent.v,
            block_pos: b.position(),
            block_angle: b.a,
            block_cog_world: b.transform.point(b.cog),
            block_vel: b.v,
            block_angvel: b.w,
        }
    }

    /// One control step towards the absolute target `action` (not clipped, as in gym-pusht).
    pub fn step(&mut self, action: [f64; 2]) -> StepInfo {
        let mut contact_points = 0usize;
        for _ in 0..SUBSTEPS {
            let ag = &mut self.space.agent;
            let p = ag.position();
            let acc_x = K_P * (action[0] - p.x) + K_V * (0.0 - ag.v.x);
            let acc_y = K_P * (action[1] - p.y) + K_V * (0.0 - ag.v.y);
            ag.v = v2(ag.v.x + acc_x * DT, ag.v.y + acc_y * DT);
            self.space.step(DT);
            contact_points += self.space.last_contact_points;
        }
        self.elapsed_steps += 1;
        let coverage = self.coverage();
        StepInfo {
            coverage,
            reward: geom::reward(coverage),
            terminated: geom::success(coverage),
            truncated: self.elapsed_steps >= MAX_EPISODE_STEPS,
            n_contacts: contact_points.div_ceil(1000) as u32,
        }
    }

    /// Coverage of the goal by the block.
    pub fn coverage(&self) -> f64 {
        coverage_from_transform(&self.space.block.transform)
    }

    /// `obs_type="state"`.
    pub fn state_obs(&self) -> StateObs {
        let a = self.space.agent.position();
        let b = self.space.block.position();
        [a.x, a.y, b.x, b.y, py_mod_2pi(self.space.block.a)]
    }

    /// `obs_type="environment_state_agent_pos"`.
    pub fn env_state_obs(&self) -> EnvStateObs {
        let a = self.space.agent.position();
        EnvStateObs {
            environment_state: keypoints(self.space.block.position(), self.space.block.a),
            agent_pos: [a.x, a.y],
        }
    }

    /// The agent position (`agent_pos` of the dict observations).
    pub fn agent_pos(&self) -> [f64; 2] {
        let a = self.space.agent.position();
        [a.x, a.y]
    }

    /// The 512×512 frame (`_draw`), with this simulator's own contact dashes.
    pub fn render_512(&mut self, frame: &mut Frame512) {
        self.space.contact_segments(&mut self.segs);
        let b = &self.space.block;
        render::draw_scene(frame, self.space.agent.position(), &b.transform, &self.segs);
    }

    /// `obs_type="pixels"`: the 96×96 observation.
    pub fn pixels(&mut self, frame: &mut Frame512, out: &mut Obs96) {
        self.render_512(frame);
        render::resize_96(frame, out);
    }

    /// The pusher-centred second view ([`render::pusher_view_96`]) of the frame last rendered
    /// into `frame` (call [`PushT::pixels`] first).
    pub fn pusher_view(&self, frame: &Frame512, out: &mut Obs96) {
        render::pusher_view_96(frame, self.space.agent.position(), out);
    }

    /// `obs_type="pixels_agent_pos"`: pixels and agent position.
    pub fn pixels_agent_pos(&mut self, frame: &mut Frame512, out: &mut Obs96) -> [f64; 2] {
        self.pixels(frame, out);
        self.agent_pos()
    }
}
