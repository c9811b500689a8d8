//! A state-based Push-T expert: sampling-based model-predictive control (the cross-entropy method)
//! over short sequences of absolute pusher targets, with this simulator itself as the model.
//!
//! The expert has the action interface of a policy: once per 10 Hz control step it is given the
//! environment and returns one absolute pusher target `[x, y]` (px). To choose it, it clones the
//! environment (the clone carries the whole solver state, so a rollout predicts the real future
//! exactly) and runs the cross-entropy method:
//!
//! * a plan is `horizon` targets; samples perturb the current mean plan with Gaussian noise drawn
//!   at `knots` evenly spaced knots and linearly interpolated in between (smooth pushes), clipped
//!   to the window;
//! * every sample is rolled out and scored by [`Expert::rollout_cost`]: the mean distance of the
//!   block's 8 keypoints to the goal's (position and angle in one px measure), averaged over the
//!   horizon plus a terminal weight, `1 − coverage` at the end, the pusher's distance to the block
//!   (so that it comes into contact when no push helps yet) and a small cost on pusher travel;
//!   reaching success (coverage > 0.95) inside the horizon earns a bonus that grows the earlier it
//!   happens;
//! * the best `elites` set the next mean and standard deviation; the best plan found so far is
//!   kept as a candidate in every iteration and carried (shifted by one step) to the next decision,
//!   together with two guide plans (holding still, the scripted "push towards the goal" mover).
//!
//! The sampler is a SplitMix64 generator with Box–Muller normals seeded from the episode seed, so
//! an episode is a pure function of its seed and the [`ExpertConfig`].
//!
//! **Demonstration mode** ([`ExpertConfig::demo`], `--demo`): the same planner with the action
//! interface of a teleoperator, so that a policy can imitate it. Every target of a plan (sampled,
//! guide or carried) is projected, inside its rollout, to move at most
//! [`ExpertConfig::max_step_px`] from the previous target and to stay within
//! [`ExpertConfig::max_lead_px`] of the pusher, and a cost on the target's acceleration keeps the
//! path smooth: the commanded target then moves like a mouse cursor that the pusher follows,
//! where the default mode jumps across the table between steps.

use crate::env::PushT;
use crate::geom::{keypoints, BLOCK_SHAPES, GOAL_POSE};
use crate::quantile::{quantile, Method, Sample};
use crate::scripted::scripted_action;
use crate::vec2::{v2, V2};
use indicatif::ProgressBar;
use wrist_convert::Progress;

/// Tuning of the expert.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExpertConfig {
    /// Control steps in a plan (10 Hz).
    pub horizon: usize,
    /// Noise knots per plan (linear interpolation in between).
    pub knots: usize,
    /// Plans rolled out per iteration.
    pub samples: usize,
    /// Cross-entropy iterations per decision.
    pub iterations: usize,
    /// Best plans that set the next distribution.
    pub elites: usize,
    /// Standard deviation of the first iteration's noise, px.
    pub init_std: f64,
    /// Lower bound of the standard deviation, px.
    pub min_std: f64,
    /// Weight of the terminal keypoint error (on top of the horizon mean).
    pub w_terminal: f64,
    /// Weight of `1 − coverage` at the end of the plan (px-equivalent).
    pub w_coverage: f64,
    /// Weight of the pusher's distance to the block at the end of the plan.
    pub w_contact: f64,
    /// Weight of the pusher's mean step length (travel), per px.
    pub w_travel: f64,
    /// Bonus for success, per remaining step of the horizon.
    pub success_bonus: f64,
    /// Demonstration mode: the most a target moves from the previous one, px (`INFINITY`: no
    /// bound).
    pub max_step_px: f64,
    /// Demonstration mode: the most a target lies from the pusher's centre, px (`INFINITY`: no
    /// bound).
    pub max_lead_px: f64,
    /// Weight of the target's mean acceleration (second difference), per px.
    pub w_accel: f64,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        ExpertConfig {
            horizon: 16,
            knots: 4,
            samples: 40,
            iterations: 3,
            elites: 6,
            init_std: 60.0,
            min_std: 4.0,
            w_terminal: 1.0,
            w_coverage: 40.0,
            w_contact: 0.05,
            w_travel: 0.01,
            success_bonus: 20.0,
            max_step_px: f64::INFINITY,
            max_lead_px: f64::INFINITY,
            w_accel: 0.0,
        }
    }
}

impl ExpertConfig {
    /// The demonstration mode: targets move at most 20 px per control step and stay within 50 px
    /// of the pusher, plans are 24 steps long (a bounded target needs longer to reach the
    /// block), and acceleration and the pusher's distance to the block cost more (see the module
    /// documentation).
    pub fn demo() -> Self {
        ExpertConfig {
            horizon: 24,
            w_contact: 0.5,
            max_step_px: 20.0,
            max_lead_px: 50.0,
            w_accel: 0.3,
            ..ExpertConfig::default()
        }
    }

    /// Whether targets are projected (a step or lead bound is set).
    pub fn bounded(&self) -> bool {
        self.max_step_px.is_finite() || self.max_lead_px.is_finite()
    }

    /// `target` moved at most `max_step_px` from `prev`, then at most `max_lead_px` from the
    /// pusher at `agent` (both bounds by scaling the offset; the result is clipped to the window).
    pub fn project(&self, target: [f64; 2], prev: [f64; 2], agent: [f64; 2]) -> [f64; 2] {
        fn pull(p: [f64; 2], from: [f64; 2], r: f64) -> [f64; 2] {
            let (dx, dy) = (p[0] - from[0], p[1] - from[1]);
            let d = (dx * dx + dy * dy).sqrt();
            if d > r {
                [from[0] + dx * r / d, from[1] + dy * r / d]
            } else {
                p
            }
        }
        let a = pull(target, prev, self.max_step_px);
        let a = pull(a, agent, self.max_lead_px);
        [a[0].clamp(LO, HI), a[1].clamp(LO, HI)]
    }
}

/// SplitMix64 with Box–Muller normals (the sampler of the expert).
#[derive(Clone, Debug)]
pub struct SplitMix64 {
    bits: wrist_runtime::rng::NoiseRng,
    spare: Option<f64>,
}

impl SplitMix64 {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        SplitMix64 {
            bits: wrist_runtime::rng::NoiseRng::new(seed),
            spare: None,
        }
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        // the runtime's SplitMix64 word stream (same sequence as before)
        self.bits.next_u64()
    }
    /// Uniform in (0, 1].
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }
    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let r = (-2.0 * self.uniform().ln()).sqrt();
        let t = 2.0 * core::f64::consts::PI * self.uniform();
        self.spare = Some(r * t.sin());
        r * t.cos()
    }
}

/// Mean distance (px) of the block's 8 keypoints to the goal's.
pub fn keypoint_error(env: &PushT) -> f64 {
    let b = &env.space.block;
    let k = keypoints(b.position(), b.a);
    let g = keypoints(v2(GOAL_POSE[0], GOAL_POSE[1]), GOAL_POSE[2]);
    let mut s = 0.0;
    for i in 0..8 {
        s += ((k[2 * i] - g[2 * i]).powi(2) + (k[2 * i + 1] - g[2 * i + 1]).powi(2)).sqrt();
    }
    s / 8.0
}

fn seg_dist(p: V2, a: V2, b: V2) -> f64 {
    let (abx, aby) = (b.x - a.x, b.y - a.y);
    let (apx, apy) = (p.x - a.x, p.y - a.y);
    let l2 = abx * abx + aby * aby;
    let t = if l2 > 0.0 {
        ((apx * abx + apy * aby) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((apx - t * abx).powi(2) + (apy - t * aby).powi(2)).sqrt()
}

/// Distance (px) from the pusher's centre to the block's outline.
pub fn pusher_block_distance(env: &PushT) -> f64 {
    let b = &env.space.block;
    let p = env.space.agent.position();
    let mut d = f64::INFINITY;
    for shape in BLOCK_SHAPES.iter() {
        for i in 0..4 {
            let a = b.transform.point(shape[i]);
            let c = b.transform.point(shape[(i + 1) % 4]);
            d = d.min(seg_dist(p, a, c));
        }
    }
    d
}

/// Statistics of one decision.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Decision {
    /// The chosen target.
    pub action: [f64; 2],
    /// Cost of the chosen plan.
    pub cost: f64,
    /// Whether the chosen plan reaches success inside the horizon.
    pub plan_succeeds: bool,
    /// Rollouts simulated for this decision.
    pub rollouts: usize,
}

/// The MPC expert. Call [`Expert::reset`] at every episode start.
#[derive(Clone, Debug)]
pub struct Expert {
    cfg: ExpertConfig,
    rng: SplitMix64,
    /// Best plan so far (absolute targets), carried between decisions.
    best: Vec<[f64; 2]>,
    mean: Vec<[f64; 2]>,
    std: Vec<[f64; 2]>,
    cand: Vec<Vec<[f64; 2]>>,
    costs: Vec<(f64, usize, bool)>,
    noise: Vec<[f64; 2]>,
    /// The last target commanded (demonstration mode's step bound starts from it).
    prev: Option<[f64; 2]>,
}

const LO: f64 = 0.0;
const HI: f64 = 512.0;

impl Expert {
    /// An expert with `cfg`, seeded with `seed` (call [`Expert::reset`] per episode anyway).
    pub fn new(cfg: ExpertConfig, seed: u64) -> Self {
        assert!(cfg.horizon >= 1 && cfg.samples >= 1 && cfg.iterations >= 1);
        let h = cfg.horizon;
        Expert {
            cfg,
            rng: SplitMix64::new(seed),
            best: Vec::with_capacity(h),
            mean: vec![[0.0; 2]; h],
            std: vec![[0.0; 2]; h],
            cand: vec![vec![[0.0; 2]; h]; cfg.samples + 3],
            costs: Vec::with_capacity(cfg.samples + 3),
            noise: vec![[0.0; 2]; cfg.knots.max(1) + 1],
            prev: None,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ExpertConfig {
        &self.cfg
    }

    /// Starts an episode: re-seeds the sampler from the episode seed and forgets the plan.
    pub fn reset(&mut self, seed: u64) {
        self.rng = SplitMix64::new(seed ^ 0x5EED_E8E7_0000_0007);
        self.best.clear();
        self.prev = None;
    }

    /// Sets the target commanded last, from which the demonstration mode's step bound starts
    /// (the expert's own last decision otherwise; a relabelling loop that commands another
    /// driver's action sets it, [`crate::dagger`]).
    pub fn set_prev(&mut self, target: [f64; 2]) {
        self.prev = Some(target);
    }

    /// The cost of following `plan` from `env` (lower is better), and whether it succeeds.
    /// With a step or lead bound ([`ExpertConfig::bounded`]) each target is first projected
    /// ([`ExpertConfig::project`], from `prev`, the last target commanded) and written back, so
    /// that `plan` is what would be commanded.
    pub fn rollout_cost(
        cfg: &ExpertConfig,
        env: &PushT,
        plan: &mut [[f64; 2]],
        prev: [f64; 2],
    ) -> (f64, bool) {
        let mut e = env.clone();
        let h = plan.len();
        let mut sum = 0.0;
        let mut travel = 0.0;
        let mut accel = 0.0;
        let mut prev_pos = e.agent_pos();
        let (mut p1, mut p2) = (prev, prev);
        for (t, pt) in plan.iter_mut().enumerate() {
            if cfg.bounded() {
                *pt = cfg.project(*pt, p1, e.agent_pos());
            }
            let a = *pt;
            accel += ((a[0] - 2.0 * p1[0] + p2[0]).powi(2) + (a[1] - 2.0 * p1[1] + p2[1]).powi(2))
                .sqrt();
            (p2, p1) = (p1, a);
            let info = e.step(a);
            let p = e.agent_pos();
            travel += ((p[0] - prev_pos[0]).powi(2) + (p[1] - prev_pos[1]).powi(2)).sqrt();
            prev_pos = p;
            if info.terminated {
                // Success ends the episode: the remaining steps count as solved (and the rest of
                // the plan is never commanded).
                let left = (h - t - 1) as f64;
                let c = (sum + keypoint_error(&e)) / h as f64 - cfg.success_bonus * (1.0 + left)
                    + cfg.w_travel * travel / h as f64
                    + cfg.w_accel * accel / h as f64;
                return (c, true);
            }
            sum += keypoint_error(&e);
        }
        let kp = keypoint_error(&e);
        let c = sum / h as f64
            + cfg.w_terminal * kp
            + cfg.w_coverage * (1.0 - e.coverage())
            + cfg.w_contact * pusher_block_distance(&e)
            + cfg.w_travel * travel / h as f64
            + cfg.w_accel * accel / h as f64;
        (c, false)
    }

    /// The guide plan of the scripted mover (closed loop for the horizon, projected as
    /// [`Expert::rollout_cost`] projects).
    fn scripted_plan(cfg: &ExpertConfig, env: &PushT, prev: [f64; 2], out: &mut [[f64; 2]]) {
        let mut e = env.clone();
        let mut p = prev;
        for o in out.iter_mut() {
            let a = scripted_action(&e);
            let a = [a[0].clamp(LO, HI), a[1].clamp(LO, HI)];
            *o = if cfg.bounded() {
                cfg.project(a, p, e.agent_pos())
            } else {
                a
            };
            p = *o;
            e.step(*o);
        }
    }

    /// One decision: the next absolute pusher target for `env`.
    pub fn act(&mut self, env: &PushT) -> [f64; 2] {
        self.decide(env).action
    }

    /// One decision with its statistics.
    pub fn decide(&mut self, env: &PushT) -> Decision {
        let cfg = self.cfg;
        let h = cfg.horizon;
        let agent = env.agent_pos();
        let prev = self.prev.unwrap_or(agent);
        // Warm start: the best plan shifted by one step (its last target repeated).
        if self.best.len() == h {
            self.best.remove(0);
            let last = *self.best.last().unwrap_or(&agent);
            self.best.push(last);
        } else {
            self.best.clear();
            self.best.resize(h, agent);
        }
        self.mean.copy_from_slice(&self.best);
        for s in self.std.iter_mut() {
            *s = [cfg.init_std; 2];
        }
        let (mut best_cost, mut best_ok) = Self::rollout_cost(&cfg, env, &mut self.best, prev);
        let mut rollouts = 1;
        // Guides: hold still, scripted mover.
        {
            let mut hold = vec![agent; h];
            let (c, ok) = Self::rollout_cost(&cfg, env, &mut hold, prev);
            rollouts += 1;
            if c < best_cost {
                best_cost = c;
                best_ok = ok;
                self.best.copy_from_slice(&hold);
            }
            let mut sp = vec![[0.0; 2]; h];
            Self::scripted_plan(&cfg, env, prev, &mut sp);
            let (c, ok) = Self::rollout_cost(&cfg, env, &mut sp, prev);
            rollouts += 1;
            if c < best_cost {
                best_cost = c;
                best_ok = ok;
                self.best.copy_from_slice(&sp);
            }
        }
        let knots = cfg.knots.max(1);
        for _ in 0..cfg.iterations {
            self.costs.clear();
            for k in 0..cfg.samples {
                for n in self.noise.iter_mut() {
                    *n = [self.rng.normal(), self.rng.normal()];
                }
                let c = &mut self.cand[k];
                for (t, ct) in c.iter_mut().enumerate() {
                    // Position of step t on the knot grid (knot 0 at the first step).
                    let u = if h > 1 {
                        t as f64 * knots as f64 / (h - 1) as f64
                    } else {
                        0.0
                    };
                    let i = (u.floor() as usize).min(knots - 1);
                    let f = u - i as f64;
                    let (m, sd) = (self.mean[t], self.std[t]);
                    for (d, cd) in ct.iter_mut().enumerate() {
                        let z = self.noise[i][d] * (1.0 - f) + self.noise[i + 1][d] * f;
                        *cd = (m[d] + sd[d] * z).clamp(LO, HI);
                    }
                }
                let (cost, ok) = Self::rollout_cost(&cfg, env, c, prev);
                rollouts += 1;
                self.costs.push((cost, k, ok));
            }
            self.costs
                .sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap_or(core::cmp::Ordering::Equal));
            if self.costs[0].0 < best_cost {
                best_cost = self.costs[0].0;
                best_ok = self.costs[0].2;
                let k = self.costs[0].1;
                self.best.copy_from_slice(&self.cand[k]);
            }
            // Refit on the elites plus the best plan so far.
            let ne = cfg.elites.clamp(1, cfg.samples);
            for t in 0..h {
                for d in 0..2 {
                    let mut m = self.best[t][d];
                    for e in &self.costs[..ne] {
                        m += self.cand[e.1][t][d];
                    }
                    m /= (ne + 1) as f64;
                    let mut v = (self.best[t][d] - m).powi(2);
                    for e in &self.costs[..ne] {
                        v += (self.cand[e.1][t][d] - m).powi(2);
                    }
                    v /= (ne + 1) as f64;
                    self.mean[t][d] = m;
                    self.std[t][d] = v.sqrt().max(cfg.min_std);
                }
            }
        }
        self.prev = Some(self.best[0]);
        Decision {
            action: self.best[0],
            cost: best_cost,
            plan_succeeds: best_ok,
            rollouts,
        }
    }
}

/// One expert episode.
#[derive(Clone, Debug, PartialEq)]
pub struct ExpertEpisode {
    /// Reset seed.
    pub seed: u64,
    /// Steps taken.
    pub steps: u32,
    /// Coverage after the last step.
    pub final_coverage: f64,
    /// Best coverage reached.
    pub max_coverage: f64,
    /// Coverage > 0.95 within the step limit.
    pub success: bool,
    /// Compute time of every decision, microseconds.
    pub decision_us: Vec<u32>,
    /// The actions taken.
    pub actions: Vec<[f64; 2]>,
    /// The pusher's position when each action was chosen.
    pub agent: Vec<[f64; 2]>,
}

/// Runs one episode of at most `max_steps` with a fresh expert seeded by `seed`.
pub fn run_episode(cfg: &ExpertConfig, seed: u64, max_steps: u32) -> ExpertEpisode {
    let mut env = PushT::new();
    env.reset(Some(seed));
    let mut ex = Expert::new(*cfg, seed);
    ex.reset(seed);
    let mut ep = ExpertEpisode {
        seed,
        steps: 0,
        final_coverage: env.coverage(),
        max_coverage: 0.0,
        success: false,
        decision_us: Vec::new(),
        actions: Vec::new(),
        agent: Vec::new(),
    };
    for _ in 0..max_steps {
        let t = std::time::Instant::now();
        let a = ex.act(&env);
        ep.decision_us.push(t.elapsed().as_micros() as u32);
        ep.actions.push(a);
        ep.agent.push(env.agent_pos());
        let info = env.step(a);
        ep.steps += 1;
        ep.final_coverage = info.coverage;
        ep.max_coverage = ep.max_coverage.max(info.coverage);
        if info.terminated {
            ep.success = true;
            break;
        }
    }
    ep
}

/// Runs episodes `seeds` on `threads` worker threads (results in seed order).
pub fn run_episodes(
    cfg: &ExpertConfig,
    seeds: &[u64],
    max_steps: u32,
    threads: usize,
) -> Vec<ExpertEpisode> {
    run_episodes_with_progress(cfg, seeds, max_steps, threads, &ProgressBar::hidden())
}

/// [`run_episodes`], advancing `progress` by one as each episode ends.
pub fn run_episodes_with_progress(
    cfg: &ExpertConfig,
    seeds: &[u64],
    max_steps: u32,
    threads: usize,
    progress: &ProgressBar,
) -> Vec<ExpertEpisode> {
    let threads = threads.clamp(1, seeds.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut out: Vec<Option<ExpertEpisode>> = vec![None; seeds.len()];
    let results = std::sync::Mutex::new(&mut out);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if i >= seeds.len() {
                    break;
                }
                let ep = run_episode(cfg, seeds[i], max_steps);
                results.lock().expect("results lock")[i] = Some(ep);
                progress.inc(1);
            });
        }
    });
    out.into_iter().map(|e| e.expect("episode ran")).collect()
}

/// Nearest-rank percentile of sorted samples ([`Method::NearestRank`]); the default (0) for none.
fn pct<T: Sample + Default>(sorted: &[T], p: f64) -> T {
    quantile(sorted, p, Method::NearestRank).unwrap_or_default()
}

/// How a demonstrator's actions move: the target's distance to the pusher and its change
/// between consecutive steps (px), over every step of `eps`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActionStats {
    /// Mean and 90th percentile of |target − pusher|.
    pub lead_mean: f64,
    pub lead_p90: f64,
    /// Mean and 90th percentile of |target(t) − target(t−1)| (steps after the first).
    pub step_mean: f64,
    pub step_p90: f64,
    /// Mean steps per episode.
    pub mean_steps: f64,
}

/// [`ActionStats`] of `eps`.
pub fn action_stats(eps: &[ExpertEpisode]) -> ActionStats {
    let d = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let mut lead: Vec<f64> = eps
        .iter()
        .flat_map(|e| e.actions.iter().zip(&e.agent).map(|(a, p)| d(*a, *p)))
        .collect();
    let mut step: Vec<f64> = eps
        .iter()
        .flat_map(|e| e.actions.windows(2).map(|w| d(w[1], w[0])))
        .collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let p90 = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        pct(v, 0.9)
    };
    ActionStats {
        lead_mean: mean(&lead),
        lead_p90: p90(&mut lead),
        step_mean: mean(&step),
        step_p90: p90(&mut step),
        mean_steps: eps.iter().map(|e| e.steps as f64).sum::<f64>() / eps.len().max(1) as f64,
    }
}

/// `firmware-sim expert`: runs seeded episodes and prints the figures.
#[derive(clap::Args, Clone, Debug)]
pub struct ExpertArgs {
    /// Episodes (episode i uses seed + i).
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Step limit per episode (gym-pusht: 300).
    #[arg(long, default_value_t = 300)]
    pub max_steps: u32,
    /// Worker threads (episodes run in parallel; each decision is single-threaded).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Plan length, control steps.
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Rollouts per cross-entropy iteration.
    #[arg(long)]
    pub samples: Option<usize>,
    /// Cross-entropy iterations per decision.
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Print one line per episode.
    #[arg(long)]
    pub verbose: bool,
    /// Demonstration mode ([`ExpertConfig::demo`]): bounded, smooth targets a policy can imitate.
    #[arg(long)]
    pub demo: bool,
    /// Bound on the target's move per step, px (overrides the mode's).
    #[arg(long)]
    pub max_step_px: Option<f64>,
    /// Bound on the target's distance to the pusher, px (overrides the mode's).
    #[arg(long)]
    pub max_lead_px: Option<f64>,
    /// Weight of the target's acceleration (overrides the mode's).
    #[arg(long)]
    pub w_accel: Option<f64>,
    /// Weight of the pusher's distance to the block (overrides the mode's).
    #[arg(long)]
    pub w_contact: Option<f64>,
}

impl ExpertArgs {
    /// The expert configuration these arguments select.
    pub fn config(&self) -> ExpertConfig {
        let mut c = if self.demo {
            ExpertConfig::demo()
        } else {
            ExpertConfig::default()
        };
        if let Some(h) = self.horizon {
            c.horizon = h;
        }
        if let Some(s) = self.samples {
            c.samples = s;
        }
        if let Some(i) = self.iterations {
            c.iterations = i;
        }
        if let Some(v) = self.max_step_px {
            c.max_step_px = v;
        }
        if let Some(v) = self.max_lead_px {
            c.max_lead_px = v;
        }
        if let Some(v) = self.w_accel {
            c.w_accel = v;
        }
        if let Some(v) = self.w_contact {
            c.w_contact = v;
        }
        c
    }
}

/// Worker threads: `n`, or all available cores for 0.
pub fn threads_or_all(n: usize) -> usize {
    if n > 0 {
        n
    } else {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    }
}

/// The summary lines of a set of expert episodes.
pub fn format_report(cfg: &ExpertConfig, eps: &[ExpertEpisode], verbose: bool) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let _ = writeln!(o, "expert: {cfg:?}");
    if verbose {
        for e in eps {
            let _ = writeln!(
                o,
                "  seed {:>6}: {:>3} steps, final coverage {:.3}, max {:.3}, success {}",
                e.seed, e.steps, e.final_coverage, e.max_coverage, e.success
            );
        }
    }
    let n = eps.len().max(1) as f64;
    let succ = eps.iter().filter(|e| e.success).count();
    let mut steps: Vec<u32> = eps.iter().filter(|e| e.success).map(|e| e.steps).collect();
    steps.sort_unstable();
    let (first, last) = (
        eps.first().map_or(0, |e| e.seed),
        eps.last().map_or(0, |e| e.seed),
    );
    let _ = writeln!(
        o,
        "seeds {first}..={last}: success {succ}/{} ({:.1}%), mean final coverage {:.4}, mean max coverage {:.4}, median steps to success {}",
        eps.len(),
        100.0 * succ as f64 / n,
        eps.iter().map(|e| e.final_coverage).sum::<f64>() / n,
        eps.iter().map(|e| e.max_coverage).sum::<f64>() / n,
        pct(&steps, 0.5)
    );
    let failed: Vec<String> = eps
        .iter()
        .filter(|e| !e.success)
        .map(|e| format!("{} ({:.3})", e.seed, e.max_coverage))
        .collect();
    if !failed.is_empty() {
        let _ = writeln!(o, "failed seeds (max coverage): {}", failed.join(", "));
    }
    let st = action_stats(eps);
    let _ = writeln!(
        o,
        "actions: target to pusher mean {:.1} px (p90 {:.1}), change per step mean {:.1} px (p90 {:.1}), mean episode {:.1} steps",
        st.lead_mean, st.lead_p90, st.step_mean, st.step_p90, st.mean_steps
    );
    let mut d: Vec<u32> = eps
        .iter()
        .flat_map(|e| e.decision_us.iter().copied())
        .collect();
    d.sort_unstable();
    let ms = |u: u32| u as f64 / 1000.0;
    let _ = writeln!(
        o,
        "decision time: median {:.2} ms, p99 {:.2} ms, max {:.2} ms over {} decisions ({} rollouts of {} steps each)",
        ms(pct(&d, 0.5)),
        ms(pct(&d, 0.99)),
        ms(d.last().copied().unwrap_or(0)),
        d.len(),
        3 + cfg.samples * cfg.iterations,
        cfg.horizon
    );
    o
}

/// Runs `firmware-sim expert`.
pub fn run_cli(a: &ExpertArgs) -> anyhow::Result<()> {
    let cfg = a.config();
    let seeds: Vec<u64> = (0..a.episodes as u64).map(|i| a.seed + i).collect();
    let threads = threads_or_all(a.threads);
    let t = std::time::Instant::now();
    let bar = Progress::Terminal.bar(seeds.len() as u64, "expert episodes");
    let eps = run_episodes_with_progress(&cfg, &seeds, a.max_steps, threads, &bar);
    bar.finish_and_clear();
    print!("{}", format_report(&cfg, &eps, a.verbose));
    println!(
        "wall time {:.1} s on {threads} threads (decision times are per thread, measured while {threads} episodes run at once)",
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
