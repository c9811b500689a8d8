//! The device loop: the no_std runtime driving the Push-T simulator as firmware would, at a
//! 10 Hz control clock, with per-step compute time measured against a deadline.
//!
//! Each control step: the camera (the simulator's 96×96 `pixels`) and the robot state
//! (`agent_pos`) are read, `select_action` runs (computing a chunk inside this step when the
//! action queue is empty, as LeRobot does), its wall time is checked against the deadline (a miss
//! is counted and reported, never hidden), and the action is sent to the simulator. The arena is
//! allocated once, before the first step; heap allocations inside `select_action` are counted by
//! [`CountingAlloc`] (installed by the `firmware-sim` binary) and must stay 0.

mod alloc;
mod summary;

pub use alloc::{allocations_counted, count_allocations, CountingAlloc};
pub use summary::{
    first_block_divergence, format_fault_counts, format_summary, pcts, wilson95, Episode, Fnv1a,
    Latencies, Pcts, Summary,
};

use crate::env::PushT;
use crate::faults::{FaultCounts, FaultRates, Injected, Injector, JumpClock};
use crate::render::{Frame512, Obs96, OBS};
pub use crate::scripted::scripted_action;
use indicatif::ProgressBar;
use wrist_runtime::guard::{Fault, Guard, GuardConfig, Input, Source};
use wrist_runtime::integrity::{table_len, Scrubber};
use wrist_runtime::platform::Clock;
use wrist_runtime::{Observation, Policy};

/// The host clock (the runtime's, with `std`).
pub use wrist_runtime::platform::StdClock;

/// Who acts.
pub enum Driver<'p, 'a> {
    /// The diffusion policy on the runtime.
    Policy(&'p mut Policy<'a>),
    /// The scripted, state-based mover of the golden data: c = block centre of gravity,
    /// d = unit(c → (256, 256)), q = c − 70d; target q while the pusher is more than 20 px from
    /// q, else c + 40d.
    Scripted,
    /// The state-based MPC expert (`crate::expert`), re-seeded with every episode's seed.
    Expert(&'p mut crate::expert::Expert),
}

/// Loop settings.
#[derive(Clone, Debug)]
pub struct LoopConfig {
    /// Episodes to run.
    pub episodes: usize,
    /// Seed of the first episode (episode i uses seed + i).
    pub seed: u64,
    /// Control-step compute deadline, microseconds.
    pub deadline_us: u64,
    /// Episode step limit (gym-pusht: 300).
    pub max_steps: u32,
    /// Keep the 512×512 frames (with the action target) of the first episode.
    pub record_first_episode: bool,
    /// The arm waits for the policy's first action of an episode (LeRobot's async client
    /// does: it acts once the first chunk has arrived): the first control step has no
    /// deadline, its compute is reported as "first action" instead. Off, it is a control
    /// step like the others.
    pub first_action_waits: bool,
}

/// Faults to inject and how the guard in front of the policy is set up.
#[derive(Clone, Debug)]
pub struct FaultSetup {
    /// Injection rates (all 0: none).
    pub rates: FaultRates,
    /// The guard's settings (the default: transparent while nothing is faulty).
    pub guard: GuardConfig,
    /// Bytes of the blob re-checked per control step (0: no integrity re-check).
    pub scrub_bytes: usize,
}

impl Default for FaultSetup {
    /// No faults, no re-check, and a guard that passes every action through: no range, blank
    /// frame or deadline checks ([`GuardConfig::pass_through`]).
    fn default() -> Self {
        FaultSetup {
            rates: FaultRates::default(),
            guard: GuardConfig::pass_through(),
            scrub_bytes: 0,
        }
    }
}

/// gym-pusht's `render()` marker (`cv2.drawMarker(MARKER_CROSS)`, red), at the 512 scale:
/// size int(8/96·512) = 42, thickness int(512/96) = 5.
pub fn draw_action_marker(rgb: &mut [u8], target: [f64; 2]) {
    let (cx, cy) = (target[0] as i64, target[1] as i64);
    let half = 21i64;
    let t = 5i64;
    for d in -half..=half {
        for w in -(t / 2)..=(t / 2) {
            for (x, y) in [(cx + d, cy + w), (cx + w, cy + d)] {
                if (0..512).contains(&x) && (0..512).contains(&y) {
                    let i = ((y * 512 + x) * 3) as usize;
                    rgb[i..i + 3].copy_from_slice(&[255, 0, 0]);
                }
            }
        }
    }
}

/// Runs the episodes.
pub fn run(driver: Driver<'_, '_>, cfg: &LoopConfig) -> Result<Summary, wrist_runtime::Error> {
    run_with_progress(driver, cfg, &ProgressBar::hidden())
}

/// [`run`], advancing `progress` by one after every episode. The bar is only touched between
/// episodes, outside the control steps whose allocations are counted (and it must not tick on
/// its own: a ticker thread allocating while the counter is armed would be counted).
pub fn run_with_progress(
    driver: Driver<'_, '_>,
    cfg: &LoopConfig,
    progress: &ProgressBar,
) -> Result<Summary, wrist_runtime::Error> {
    run_on(&mut Rig::new(), driver, cfg, progress)
}

/// What a policy camera sees in the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    /// The scene frame (gym-pusht's `pixels`).
    Scene,
    /// The pusher-centred view, the wrist-camera analogue ([`crate::render::pusher_view_96`]).
    Pusher,
}

/// The view of each of a policy's cameras (up to four): a camera whose key names a wrist or a
/// gripper (`observation.images.wrist`, `.gripper`, `.left_wrist`, …) sees the pusher-centred
/// view and the others the scene; where no key does, camera 0 sees the scene and the others the
/// pusher view (the golden generator's layout).
pub fn camera_views(driver: &Driver<'_, '_>) -> [View; 4] {
    let mut v = [View::Scene, View::Pusher, View::Pusher, View::Pusher];
    if let Driver::Policy(p) = driver {
        let wristlike = |k: &str| {
            let name = k.rsplit('.').next().unwrap_or(k).to_ascii_lowercase();
            name.contains("wrist") || name.contains("gripper")
        };
        if p.camera_keys().any(wristlike) {
            for (slot, k) in v.iter_mut().zip(p.camera_keys()) {
                *slot = if wristlike(k) {
                    View::Pusher
                } else {
                    View::Scene
                };
            }
        }
    }
    v
}

/// The simulator side of the loop: the environment and the frame buffers, allocated once and
/// reused by every [`run_on`] (a long run in several parts allocates them once).
pub struct Rig {
    env: PushT,
    frame: Frame512,
    obs: Box<Obs96>,
    /// The pusher-centred second view, for a policy with two cameras.
    near: Box<Obs96>,
}

impl Rig {
    /// A new environment and frame buffers.
    pub fn new() -> Self {
        Rig {
            env: PushT::new(),
            frame: Frame512::new(),
            obs: Box::new([0; 96 * 96 * 3]),
            near: Box::new([0; 96 * 96 * 3]),
        }
    }
}

impl Default for Rig {
    fn default() -> Self {
        Self::new()
    }
}

/// Whether a policy's inputs and outputs are what this simulator gives and takes: a 2-D agent
/// position as the state, a 2-D absolute pusher target as the action, gym-pusht's 16 block
/// keypoint coordinates as the environment state (or none), and 96×96 frames from at most four
/// cameras. The error names the mismatch and what the simulator has instead, so that a policy
/// trained on another task or observation type is refused before its first step.
pub fn check_policy_fits(m: &wrist_runtime::config::ModelConfig) -> Result<(), String> {
    use crate::dataset::ENV_STATE_DIM;
    let mut bad = Vec::new();
    if m.state_dim != 2 {
        bad.push(format!(
            "its state has {} values, the simulator's agent position 2",
            m.state_dim
        ));
    }
    if m.action_dim != 2 {
        bad.push(format!(
            "its action has {} values, the simulator takes a 2-D pusher target",
            m.action_dim
        ));
    }
    if m.env_state_dim != 0 && m.env_state_dim as usize != ENV_STATE_DIM {
        bad.push(format!(
            "its environment state has {} values, the simulator's (gym-pusht's \
             environment_state_agent_pos keypoints) {ENV_STATE_DIM}",
            m.env_state_dim
        ));
    }
    if m.n_cameras > 0 && (m.image.height as usize, m.image.width as usize) != (OBS, OBS) {
        bad.push(format!(
            "its cameras give {}×{} frames, the simulator renders {OBS}×{OBS}",
            m.image.height, m.image.width
        ));
    }
    if m.n_cameras > 4 {
        bad.push(format!(
            "it has {} cameras, the simulator renders at most 4",
            m.n_cameras
        ));
    }
    if bad.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "the policy does not fit the Push-T simulator: {}",
            bad.join("; ")
        ))
    }
}

/// [`run_with_progress`] on a given [`Rig`].
pub fn run_on(
    rig: &mut Rig,
    driver: Driver<'_, '_>,
    cfg: &LoopConfig,
    progress: &ProgressBar,
) -> Result<Summary, wrist_runtime::Error> {
    run_on_faults(rig, driver, cfg, &FaultSetup::default(), progress)
}

/// [`run_on`] with faults injected as `setup` says: a policy runs behind the runtime's guard
/// (always: without faults it passes every action through unchanged), the injected faults and
/// the guard's verdicts are counted per episode ([`Episode::faults`]).
pub fn run_on_faults(
    rig: &mut Rig,
    driver: Driver<'_, '_>,
    cfg: &LoopConfig,
    setup: &FaultSetup,
    progress: &ProgressBar,
) -> Result<Summary, wrist_runtime::Error> {
    let clock = StdClock::default();
    // an injected overrun: the guard's step timer reads a step longer than the deadline
    let jclock = JumpClock::new(
        &clock,
        setup.guard.deadline_us.unwrap_or(cfg.deadline_us) + 1,
    );
    let Rig {
        env,
        frame,
        obs,
        near,
    } = rig;
    let obs: &mut Obs96 = obs;
    let near: &mut Obs96 = near;
    let mut lat = Latencies::default();
    let mut episodes = Vec::new();
    let mut frames = Vec::new();
    let schedule = match &driver {
        Driver::Policy(p) => match p.schedule() {
            wrist_runtime::Schedule::Synchronous if !p.feature_cache() => {
                "synchronous (re-encoding)".to_string()
            }
            wrist_runtime::Schedule::Synchronous => "synchronous".to_string(),
            wrist_runtime::Schedule::ChunkAhead(_) => "chunk-ahead".to_string(),
        },
        _ => String::new(),
    };
    let (arena_bytes, blob_bytes, name) = match &driver {
        Driver::Policy(p) => (p.plan().total_bytes, 0, "policy".to_string()),
        Driver::Scripted => (0, 0, "scripted mover".to_string()),
        Driver::Expert(_) => (0, 0, "MPC expert (cross-entropy method)".to_string()),
    };
    let mut act = [0.0f32; 2];
    let views_of = camera_views(&driver);
    let is_policy = matches!(driver, Driver::Policy(_));
    let mut control_allocs = 0u64;
    let mut digest = Fnv1a::new();
    // the integrity re-check's table, allocated once before any control step
    let n = setup.scrub_bytes;
    let blob = match &driver {
        Driver::Policy(p) if n > 0 => Some(p.blob()),
        _ => None,
    };
    let mut table = vec![0u32; blob.map_or(0, |b| table_len(b.len(), n))];
    let mut scrub = match blob {
        Some(b) => Some(Scrubber::new(b, n, &mut table)?),
        None => None,
    };
    let (mut guard, mut other) = match driver {
        Driver::Policy(p) => {
            let g = Guard::new(p, setup.guard.clone())?;
            (
                Some(match scrub.as_mut() {
                    Some(s) => g.with_scrubber(s),
                    None => g,
                }),
                None,
            )
        }
        d => (None, Some(d)),
    };
    let zero_frame = vec![0u8; 96 * 96 * 3];
    for e in 0..cfg.episodes {
        let seed = cfg.seed + e as u64;
        env.reset(Some(seed));
        let mut injector = Injector::new(&setup.rates, seed);
        if let Some(g) = guard.as_mut() {
            g.reset();
            g.policy_mut().set_seed(seed);
        }
        if let Some(Driver::Expert(x)) = &mut other {
            x.reset(seed);
        }
        let mut ep = Episode {
            seed,
            steps: 0,
            final_coverage: 0.0,
            max_coverage: 0.0,
            success: false,
            coverage: Vec::new(),
            deadline_misses: 0,
            block_pose: Vec::new(),
            faults: FaultCounts::default(),
        };
        for k in 0..cfg.max_steps {
            let waits = k == 0 && cfg.first_action_waits;
            let t = clock.now_us();
            let agent = env.pixels_agent_pos(frame, obs);
            let cameras = match &guard {
                Some(g) => g.policy().config().n_cameras as usize,
                None => 1,
            };
            if views_of[..cameras].contains(&View::Pusher) {
                env.pusher_view(frame, near);
            }
            lat.render_us.push((clock.now_us() - t) as u32);
            let target = match (&mut guard, &mut other) {
                (Some(g), _) => {
                    let (state_dim, env_dim) = {
                        let c = g.policy().config();
                        (c.state_dim as usize, c.env_state_dim as usize)
                    };
                    let mut state = [agent[0] as f32, agent[1] as f32];
                    // each camera's view ([`camera_views`])
                    let mut views: [&[u8]; 4] = views_of.map(|v| match v {
                        View::Scene => &obs[..],
                        View::Pusher => &near[..],
                    });
                    // a policy with an environment state gets gym-pusht's (the 16 block
                    // keypoint coordinates, `obs_type="environment_state_agent_pos"`); one of
                    // another size is refused by the guard as a wrong-size input
                    let mut keypoints = env.env_state_obs().environment_state.map(|v| v as f32);
                    let inj = injector.draw(state_dim + env_dim);
                    match inj {
                        Injected::Zero if cameras > 0 => {
                            views = [&zero_frame[..]; 4];
                        }
                        Injected::Zero => {
                            state = [0.0; 2];
                            keypoints = [0.0; 16];
                        }
                        Injected::Corrupt if cameras > 0 => {
                            views[0] = &views[0][..views[0].len() - 96 * 3];
                        }
                        Injected::Corrupt => state[0] = 1e6,
                        Injected::Nan(i) if i < state_dim => state[i.min(1)] = f32::NAN,
                        Injected::Nan(i) => keypoints[(i - state_dim).min(15)] = f32::NAN,
                        Injected::Overrun => jclock.arm(true),
                        _ => {}
                    }
                    let env_state: &[f32] = if env_dim > 0 { &keypoints } else { &[] };
                    let input = match inj {
                        Injected::Drop => Input::Missing,
                        Injected::Delay => Input::Stale,
                        _ => Input::Fresh(Observation {
                            images: &views[..cameras],
                            state: &state,
                            env_state,
                        }),
                    };
                    let t0 = clock.now_us();
                    let (v, n) = count_allocations(|| g.tick(input, None, &mut act, &jclock));
                    jclock.arm(false);
                    control_allocs += n;
                    let dt = clock.now_us() - t0;
                    if waits {
                        lat.first_action_us.push(dt as u32);
                    } else {
                        lat.control_step_us.push(dt as u32);
                    }
                    if let Some(info) = &v.info {
                        lat.encoder_us.extend_from_slice(&info.encode_us);
                        lat.denoise_step_us.extend_from_slice(&info.step_us);
                        if info.chunk_computed {
                            lat.chunk_us.push(info.chunk_us);
                        }
                    }
                    if dt > cfg.deadline_us && !waits {
                        ep.deadline_misses += 1;
                    }
                    ep.faults.injected += (inj != Injected::None) as u32;
                    ep.faults.add(&v);
                    // without injected faults, a policy that does not fit the loop (a state of
                    // another size) or fails is the run's error, as without the guard
                    if let (false, Some(Fault::BadShape(e) | Fault::Policy(e))) =
                        (setup.rates.any(), v.fault)
                    {
                        return Err(e);
                    }
                    match v.source {
                        Source::None => [agent[0], agent[1]],
                        _ => {
                            let (lo, hi) = g.bounds();
                            let ok = act
                                .iter()
                                .zip(lo.iter().zip(hi))
                                .all(|(a, (l, h))| a.is_finite() && l <= a && a <= h);
                            ep.faults.unsafe_actions += (!ok) as u32;
                            [act[0] as f64, act[1] as f64]
                        }
                    }
                }
                (None, Some(Driver::Policy(_))) | (None, None) => [agent[0], agent[1]],
                (None, Some(Driver::Scripted)) => {
                    let t0 = clock.now_us();
                    let a = scripted_action(env);
                    let dt = clock.now_us() - t0;
                    lat.control_step_us.push(dt as u32);
                    if dt > cfg.deadline_us {
                        ep.deadline_misses += 1;
                    }
                    a
                }
                (None, Some(Driver::Expert(x))) => {
                    let t0 = clock.now_us();
                    let a = x.act(env);
                    let dt = clock.now_us() - t0;
                    lat.control_step_us.push(dt as u32);
                    if dt > cfg.deadline_us {
                        ep.deadline_misses += 1;
                    }
                    a
                }
            };
            if cfg.record_first_episode && e == 0 {
                env.render_512(frame);
                let mut rgb = frame.px.clone();
                draw_action_marker(&mut rgb, target);
                frames.push(rgb);
            }
            digest.add(&target[0].to_bits().to_le_bytes());
            digest.add(&target[1].to_bits().to_le_bytes());
            let t = clock.now_us();
            let info = env.step(target);
            lat.sim_step_us.push((clock.now_us() - t) as u32);
            ep.steps += 1;
            ep.coverage.push(info.coverage);
            let b = env.body_state();
            ep.block_pose
                .push([b.block_pos.x, b.block_pos.y, b.block_angle]);
            ep.max_coverage = ep.max_coverage.max(info.coverage);
            ep.final_coverage = info.coverage;
            if info.terminated {
                ep.success = true;
                break;
            }
        }
        episodes.push(ep);
        progress.inc(1);
    }
    let misses = episodes.iter().map(|e| e.deadline_misses).sum();
    let steps: u32 = episodes.iter().map(|e| e.steps).sum();
    let exempt = if cfg.first_action_waits && is_policy {
        episodes.iter().filter(|e| e.steps > 0).count() as u32
    } else {
        0
    };
    Ok(Summary {
        driver: name,
        schedule,
        episodes,
        latencies: lat,
        deadline_us: cfg.deadline_us,
        deadline_misses: misses,
        control_steps: steps,
        deadline_steps: steps - exempt,
        arena_bytes,
        blob_bytes,
        heap_allocations_during_control: control_allocs,
        action_digest: digest.0,
        frames,
    })
}
