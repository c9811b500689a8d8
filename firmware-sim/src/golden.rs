//! Reading the gym-pusht golden data (`shared/golden/pusht` format) and checking this simulator
//! against it. Every file is optional and every list is read to its end: nothing assumes counts.
//!
//! Tolerances (named, from the golden README): resets floats 1e-12 ([`TOL_RESET`]), pusher path
//! 1e-9 px ([`TOL_AGENT`]), coverage and reward 1e-12 ([`TOL_COVERAGE`]), images byte-equal, block
//! one-step motion median ≤ 0.05 px, p90 ≤ 0.5 px, median angle ≤ 1e-3 rad.

use std::io::Read;
use std::path::Path;

use anyhow::{anyhow, Context, Result};
use serde_json::Value;
use sha2::{Digest, Sha256};

use crate::env::{py_mod_2pi, BodyState, PushT};
use crate::geom::{self, block_transform_from_pose};
use crate::np_random::{Generator, Pcg64, SeedSequence};
use crate::quantile::{self, Method};
use crate::render::{draw_scene, resize_96, Frame512, Obs96, OBS};
use crate::vec2::{v2, V2};

pub const TOL_RESET: f64 = 1e-12;
pub const TOL_AGENT: f64 = 1e-9;
pub const TOL_COVERAGE: f64 = 1e-12;
pub const BLOCK_MEDIAN_PX: f64 = 0.05;
pub const BLOCK_P90_PX: f64 = 0.5;
pub const BLOCK_MEDIAN_RAD: f64 = 1e-3;
/// A recorded state whose arbiters penetrate deeper than this is flagged "deep".
pub const DEEP_PENETRATION_PX: f64 = 2.0;

/// One line of the report.
#[derive(Clone, Debug)]
pub struct Check {
    pub name: String,
    pub figures: String,
    pub pass: bool,
}

impl core::fmt::Display for Check {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{} {}: {}",
            if self.pass { "PASS" } else { "FAIL" },
            self.name,
            self.figures
        )
    }
}

fn f(v: &Value) -> Result<f64> {
    v.as_f64()
        .ok_or_else(|| anyhow!("expected a number, got {v}"))
}
fn v2j(v: &Value) -> Result<V2> {
    Ok(v2(f(&v[0])?, f(&v[1])?))
}
fn hex_u128(v: &Value) -> Result<u128> {
    let s = v.as_str().ok_or_else(|| anyhow!("expected a hex string"))?;
    u128::from_str_radix(s.trim_start_matches("0x"), 16).context("hex")
}
fn read_json(path: &Path) -> Result<Value> {
    let s = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&s).with_context(|| format!("parsing {}", path.display()))
}
fn arr(v: &Value) -> &[Value] {
    v.as_array().map(|a| a.as_slice()).unwrap_or(&[])
}

/// Reads a gzipped raw image stack.
pub fn read_gz(path: &Path) -> Result<Vec<u8>> {
    let raw = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    flate2::read::GzDecoder::new(&raw[..])
        .read_to_end(&mut out)
        .with_context(|| format!("gunzip {}", path.display()))?;
    Ok(out)
}

/// Parses a recorded body state (`agent_pos`, `agent_vel`, `block_pos`, ...).
pub fn body_state(v: &Value) -> Result<BodyState> {
    Ok(BodyState {
        agent_pos: v2j(&v["agent_pos"])?,
        agent_vel: v2j(&v["agent_vel"])?,
        block_pos: v2j(&v["block_pos"])?,
        block_angle: f(&v["block_angle"])?,
        block_cog_world: v2j(&v["block_cog_world"])?,
        block_vel: v2j(&v["block_vel"])?,
        block_angvel: f(&v["block_angvel"])?,
    })
}

fn segments(v: &Value) -> Result<Vec<[f64; 4]>> {
    arr(v)
        .iter()
        .map(|s| Ok([f(&s[0])?, f(&s[1])?, f(&s[2])?, f(&s[3])?]))
        .collect()
}

fn sha_hex(b: &[u8]) -> String {
    let d = Sha256::digest(b);
    d.iter().map(|x| format!("{x:02x}")).collect()
}

/// Renders a recorded scene (agent position, block origin and angle, contact segments).
pub fn render_recorded(
    frame: &mut Frame512,
    obs: &mut Obs96,
    agent: V2,
    block_pos: V2,
    angle: f64,
    segs: &[[f64; 4]],
) {
    draw_scene(
        frame,
        agent,
        &block_transform_from_pose(block_pos, angle),
        segs,
    );
    resize_96(frame, obs);
}

fn maxabs(a: f64, b: f64) -> f64 {
    (a - b).abs()
}

/// `rng_vectors.json`.
pub fn check_rng(path: &Path) -> Result<Vec<Check>> {
    let v = read_json(path)?;
    let (mut n, mut bad) = (0, Vec::new());
    for e in arr(&v) {
        n += 1;
        let seed = e["seed"]
            .as_u64()
            .map(|s| s as u128)
            .ok_or_else(|| anyhow!("seed"))?;
        let mut ok = true;
        let w = SeedSequence::new(seed).generate_state_u64(4);
        for (i, x) in arr(&e["seedseq_generate_state_u64x4"]).iter().enumerate() {
            ok &= w.get(i).map(|&wi| wi as u128) == Some(hex_u128(x)?);
        }
        let p = Pcg64::from_seed(seed);
        if !e["pcg64_state_after_init"].is_null() {
            ok &= p.state == hex_u128(&e["pcg64_state_after_init"])?;
        }
        if !e["pcg64_inc"].is_null() {
            ok &= p.inc == hex_u128(&e["pcg64_inc"])?;
        }
        let mut p2 = p.clone();
        for x in arr(&e["first_raw_u64"]) {
            ok &= p2.next_u64() as u128 == hex_u128(x)?;
        }
        if !e["reset_sample"].is_null() {
            let s = PushT::sample_reset_state(&mut Generator::from_seed(seed));
            for (i, x) in arr(&e["reset_sample"]).iter().enumerate() {
                ok &= s[i] == f(x)?;
            }
        }
        if !ok {
            bad.push(seed);
        }
    }
    Ok(vec![Check {
        name: "rng_vectors".into(),
        figures: format!("{n} seeds, {} mismatching {:?}", bad.len(), bad),
        pass: bad.is_empty(),
    }])
}

/// `resets.json`.
pub fn check_resets(path: &Path) -> Result<Vec<Check>> {
    let v = read_json(path)?;
    let mut env = PushT::new();
    let (mut n, mut sample_bad, mut max_obs, mut max_cov, mut max_state) =
        (0, 0, 0.0f64, 0.0f64, 0.0f64);
    let mut max_vel = 0.0f64;
    for e in arr(&v) {
        n += 1;
        let seed = e["seed"].as_u64().ok_or_else(|| anyhow!("seed"))?;
        let mut g = Generator::from_seed(seed as u128);
        let s = PushT::sample_reset_state(&mut g);
        if !e["sampled_state"].is_null() {
            for (i, x) in arr(&e["sampled_state"]).iter().enumerate() {
                if s[i] != f(x)? {
                    sample_bad += 1;
                    break;
                }
            }
        }
        let obs = env.reset(Some(seed));
        for (i, x) in arr(&e["obs"]).iter().enumerate() {
            max_obs = max_obs.max(maxabs(obs[i], f(x)?));
        }
        if !e["coverage"].is_null() {
            max_cov = max_cov.max(maxabs(env.coverage(), f(&e["coverage"])?));
        }
        let st = env.body_state();
        if !e["block_pos"].is_null() {
            let g = body_state(e)?;
            for d in [
                st.agent_pos.x - g.agent_pos.x,
                st.agent_pos.y - g.agent_pos.y,
                st.block_pos.x - g.block_pos.x,
                st.block_pos.y - g.block_pos.y,
                st.block_angle - g.block_angle,
                st.block_cog_world.x - g.block_cog_world.x,
                st.block_cog_world.y - g.block_cog_world.y,
            ] {
                max_state = max_state.max(d.abs());
            }
            for d in [
                st.block_vel.x - g.block_vel.x,
                st.block_vel.y - g.block_vel.y,
                st.block_angvel - g.block_angvel,
            ] {
                max_vel = max_vel.max(d.abs());
            }
        }
    }
    Ok(vec![
        Check {
            name: "resets.sample".into(),
            figures: format!("{n} seeds, {sample_bad} sampled states differ"),
            pass: sample_bad == 0,
        },
        Check {
            name: "resets.state".into(),
            figures: format!(
                "{n} seeds, max |obs err| {max_obs:.3e}, max |pose err| {max_state:.3e}, max |coverage err| {max_cov:.3e} (tol {TOL_RESET:e})"
            ),
            pass: max_obs <= TOL_RESET && max_state <= TOL_RESET && max_cov <= TOL_COVERAGE,
        },
        Check {
            name: "resets.solver_velocity".into(),
            figures: format!("{n} seeds, max |block v/w err after the reset substep| {max_vel:.3e} (info, tol 1e-6)"),
            pass: max_vel <= 1e-6,
        },
    ])
}

/// `coverage.json`.
pub fn check_coverage(path: &Path) -> Result<Vec<Check>> {
    let v = read_json(path)?;
    let (mut n, mut max_c, mut max_r, mut succ_bad) = (0, 0.0f64, 0.0f64, 0);
    for e in arr(&v) {
        n += 1;
        let c = geom::coverage(v2j(&e["block_pos"])?, f(&e["block_angle"])?);
        max_c = max_c.max(maxabs(c, f(&e["coverage"])?));
        if !e["reward"].is_null() {
            max_r = max_r.max(maxabs(geom::reward(c), f(&e["reward"])?));
        }
        if let Some(s) = e["success"].as_bool() {
            succ_bad += (geom::success(c) != s) as usize;
        }
    }
    Ok(vec![Check {
        name: "coverage".into(),
        figures: format!(
            "{n} poses, max |coverage err| {max_c:.3e}, max |reward err| {max_r:.3e}, {succ_bad} success mismatches (tol {TOL_COVERAGE:e})"
        ),
        pass: max_c <= TOL_COVERAGE && max_r <= TOL_COVERAGE && succ_bad == 0,
    }])
}

/// `render_cases.json` (+ `render_512.u8.gz`, `render_96.u8.gz` when present; else the sha256s).
pub fn check_renders(dir: &Path) -> Result<Vec<Check>> {
    let v = read_json(&dir.join("render_cases.json"))?;
    let r512 = dir.join("render_512.u8.gz");
    let r96 = dir.join("render_96.u8.gz");
    let img512 = if r512.exists() {
        Some(read_gz(&r512)?)
    } else {
        None
    };
    let img96 = if r96.exists() {
        Some(read_gz(&r96)?)
    } else {
        None
    };
    let mut frame = Frame512::new();
    let mut obs: Obs96 = [0; OBS * OBS * 3];
    let (mut n, mut bad512, mut bad96, mut diffpx) = (0, Vec::new(), Vec::new(), 0usize);
    let n512 = 512 * 512 * 3;
    let n96 = OBS * OBS * 3;
    for (i, e) in arr(&v).iter().enumerate() {
        n += 1;
        let segs = segments(&e["contact_segments"])?;
        render_recorded(
            &mut frame,
            &mut obs,
            v2j(&e["agent_pos"])?,
            v2j(&e["block_pos"])?,
            f(&e["block_angle"])?,
            &segs,
        );
        let ok512 = match &img512 {
            Some(img) if img.len() >= (i + 1) * n512 => {
                let r = &img[i * n512..(i + 1) * n512];
                diffpx += r
                    .iter()
                    .zip(frame.px.iter())
                    .filter(|(a, b)| a != b)
                    .count();
                r == &frame.px[..]
            }
            _ => e["sha256_512"]
                .as_str()
                .is_none_or(|h| h == sha_hex(&frame.px)),
        };
        let ok96 = match &img96 {
            Some(img) if img.len() >= (i + 1) * n96 => img[i * n96..(i + 1) * n96] == obs[..],
            _ => e["sha256_96"].as_str().is_none_or(|h| h == sha_hex(&obs)),
        };
        if !ok512 {
            bad512.push(i);
        }
        if !ok96 {
            bad96.push(i);
        }
    }
    Ok(vec![Check {
        name: "render_cases".into(),
        figures: format!(
            "{n} cases, 512 byte-equal {}/{n} (differing {:?}, {diffpx} bytes), 96 byte-equal {}/{n} (differing {:?})",
            n - bad512.len(),
            bad512,
            n - bad96.len(),
            bad96
        ),
        pass: bad512.is_empty() && bad96.is_empty(),
    }])
}

/// Figures of one-control-step block motion.
#[derive(Clone, Debug, Default)]
pub struct BlockStats {
    pub pos_err: Vec<f64>,
    pub ang_err: Vec<f64>,
    /// Step indices (into the episode) whose starting state had a deep penetration.
    pub deep: Vec<usize>,
    pub deep_pos_err: Vec<f64>,
    pub multi: usize,
    /// Errors over the steps where the reference block moved (contact steps).
    pub moving_pos_err: Vec<f64>,
    pub moving_ang_err: Vec<f64>,
}

/// Quantile of a sorted copy: the value at the rounded position q·(n − 1)
/// ([`Method::RoundedPosition`]); 0 for no values.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    quantile::quantile(&s, q, Method::RoundedPosition).expect("not empty")
}

/// Results for one trajectory file.
#[derive(Clone, Debug, Default)]
pub struct TrajResult {
    pub steps: usize,
    pub agent_max_err: f64,
    pub coverage_max_err: f64,
    pub reward_max_err: f64,
    pub terminated_bad: usize,
    pub sha512_checked: usize,
    pub sha512_bad: Vec<usize>,
    pub obs_checked: usize,
    pub obs_bad: Vec<usize>,
    pub block: BlockStats,
}

/// Checks one `traj_NN.json` (+ its `_obs96.u8.gz` when given).
pub fn check_traj(json: &Path, obs_gz: Option<&Path>) -> Result<TrajResult> {
    let v = read_json(json)?;
    let steps = arr(&v["steps"]);
    let actions = arr(&v["actions"]);
    let obs_all = match obs_gz {
        Some(p) if p.exists() => Some(read_gz(p)?),
        _ => None,
    };
    let mut r = TrajResult {
        steps: steps.len(),
        ..Default::default()
    };
    let mut frame = Frame512::new();
    let mut obs: Obs96 = [0; OBS * OBS * 3];
    let n96 = OBS * OBS * 3;

    // Pusher path, open loop from the first recorded state: the agent ignores the block.
    if let Some(s0) = steps.first() {
        let mut env = PushT::new();
        let st0 = body_state(s0)?;
        env.set_body_state(&st0);
        for (t, a) in actions.iter().enumerate() {
            let a = [f(&a[0])?, f(&a[1])?];
            let Some(rec) = steps.get(t + 1) else { break };
            let subs = arr(&rec["substeps"]);
            let mut ag = env.space.agent;
            for k in 0..crate::geom::SUBSTEPS {
                let p = ag.position();
                let ax = geom::K_P * (a[0] - p.x) + geom::K_V * (0.0 - ag.v.x);
                let ay = geom::K_P * (a[1] - p.y) + geom::K_V * (0.0 - ag.v.y);
                ag.v = v2(ag.v.x + ax * geom::DT, ag.v.y + ay * geom::DT);
                ag.set_position(p.plus(ag.v.plus(V2::ZERO).scale(geom::DT)));
                if let Some(sub) = subs.get(k) {
                    let gp = v2j(&sub["agent_pos"])?;
                    let gv = v2j(&sub["agent_vel"])?;
                    let p = ag.position();
                    for d in [p.x - gp.x, p.y - gp.y, ag.v.x - gv.x, ag.v.y - gv.y] {
                        r.agent_max_err = r.agent_max_err.max(d.abs());
                    }
                }
            }
            env.space.agent = ag;
            let gp = v2j(&rec["agent_pos"])?;
            let gv = v2j(&rec["agent_vel"])?;
            let p = ag.position();
            for d in [p.x - gp.x, p.y - gp.y, ag.v.x - gv.x, ag.v.y - gv.y] {
                r.agent_max_err = r.agent_max_err.max(d.abs());
            }
        }
    }

    for (t, s) in steps.iter().enumerate() {
        let bp = v2j(&s["block_pos"])?;
        let ba = f(&s["block_angle"])?;
        if !s["coverage"].is_null() {
            let c = geom::coverage(bp, ba);
            r.coverage_max_err = r.coverage_max_err.max(maxabs(c, f(&s["coverage"])?));
            if !s["reward"].is_null() {
                r.reward_max_err = r
                    .reward_max_err
                    .max(maxabs(geom::reward(c), f(&s["reward"])?));
            }
            if let Some(term) = s["terminated"].as_bool() {
                r.terminated_bad += (geom::success(c) != term) as usize;
            }
        }
        // Images from the recorded scene state.
        let has_sha = s["sha256_512"].is_string();
        let has_obs = obs_all.as_ref().is_some_and(|o| o.len() >= (t + 1) * n96);
        if (has_sha || has_obs) && !s["contact_segments"].is_null() {
            let segs = segments(&s["contact_segments"])?;
            render_recorded(&mut frame, &mut obs, v2j(&s["agent_pos"])?, bp, ba, &segs);
            if has_sha {
                r.sha512_checked += 1;
                if s["sha256_512"].as_str() != Some(sha_hex(&frame.px).as_str()) {
                    r.sha512_bad.push(t);
                }
            }
            if let (true, Some(o)) = (has_obs, &obs_all) {
                r.obs_checked += 1;
                if o[t * n96..(t + 1) * n96] != obs[..] {
                    r.obs_bad.push(t);
                }
            }
        }
        // Teacher-forced block motion over the next control step.
        if let (Some(next), Some(a)) = (steps.get(t + 1), actions.get(t)) {
            let st = body_state(s)?;
            let mut env = PushT::new();
            env.set_body_state(&st);
            env.step([f(&a[0])?, f(&a[1])?]);
            let got = env.body_state();
            let want = body_state(next)?;
            let pe = got.block_pos.minus(want.block_pos).length();
            let ae = (got.block_angle - want.block_angle).abs();
            let arbs = arr(&s["arbiters"]);
            let deep = arbs.iter().any(|a| {
                arr(&a["points"])
                    .iter()
                    .any(|p| p["dist"].as_f64().is_some_and(|d| d < -DEEP_PENETRATION_PX))
            });
            if arbs.len() > 1 {
                r.block.multi += 1;
            }
            if deep {
                r.block.deep.push(t);
                r.block.deep_pos_err.push(pe);
            }
            r.block.pos_err.push(pe);
            r.block.ang_err.push(ae);
            if want.block_pos != st.block_pos || want.block_angle != st.block_angle {
                r.block.moving_pos_err.push(pe);
                r.block.moving_ang_err.push(ae);
            }
        }
    }
    Ok(r)
}

fn block_line(name: &str, b: &BlockStats) -> Check {
    let med = quantile(&b.pos_err, 0.5);
    let p90 = quantile(&b.pos_err, 0.9);
    let p99 = quantile(&b.pos_err, 0.99);
    let mx = quantile(&b.pos_err, 1.0);
    let amed = quantile(&b.ang_err, 0.5);
    let a99 = quantile(&b.ang_err, 0.99);
    let deep_max = quantile(&b.deep_pos_err, 1.0);
    let mmed = quantile(&b.moving_pos_err, 0.5);
    let mp90 = quantile(&b.moving_pos_err, 0.9);
    let mamed = quantile(&b.moving_ang_err, 0.5);
    Check {
        name: name.into(),
        figures: format!(
            "{} steps: pos err median {med:.3e} p90 {p90:.3e} p99 {p99:.3e} max {mx:.3e} px; angle err median {amed:.3e} p99 {a99:.3e} rad; {} steps where the block moves: pos err median {mmed:.3e} p90 {mp90:.3e} px, angle median {mamed:.3e} rad; {} deep-penetration start states (> {DEEP_PENETRATION_PX} px, max pos err there {deep_max:.3e}), {} with several arbiters (limits: median {BLOCK_MEDIAN_PX}, p90 {BLOCK_P90_PX} px, angle median {BLOCK_MEDIAN_RAD} rad)",
            b.pos_err.len(),
            b.moving_pos_err.len(),
            b.deep.len(),
            b.multi
        ),
        pass: med <= BLOCK_MEDIAN_PX
            && p90 <= BLOCK_P90_PX
            && amed <= BLOCK_MEDIAN_RAD
            && mmed <= BLOCK_MEDIAN_PX
            && mp90 <= BLOCK_P90_PX
            && mamed <= BLOCK_MEDIAN_RAD,
    }
}

/// Lines for one trajectory.
pub fn traj_checks(name: &str, r: &TrajResult) -> Vec<Check> {
    let mut out = vec![
        Check {
            name: format!("{name}.agent"),
            figures: format!(
                "{} steps, max |pusher pos/vel err| {:.3e} (tol {TOL_AGENT:e})",
                r.steps, r.agent_max_err
            ),
            pass: r.agent_max_err <= TOL_AGENT,
        },
        Check {
            name: format!("{name}.coverage"),
            figures: format!(
                "max |coverage err| {:.3e}, max |reward err| {:.3e}, {} terminated mismatches",
                r.coverage_max_err, r.reward_max_err, r.terminated_bad
            ),
            pass: r.coverage_max_err <= TOL_COVERAGE
                && r.reward_max_err <= TOL_COVERAGE
                && r.terminated_bad == 0,
        },
        Check {
            name: format!("{name}.images"),
            figures: format!(
                "512 sha256 equal {}/{} (bad {:?}), 96 obs byte-equal {}/{} (bad {:?})",
                r.sha512_checked - r.sha512_bad.len(),
                r.sha512_checked,
                r.sha512_bad,
                r.obs_checked - r.obs_bad.len(),
                r.obs_checked,
                r.obs_bad
            ),
            pass: r.sha512_bad.is_empty() && r.obs_bad.is_empty(),
        },
    ];
    out.push(block_line(&format!("{name}.block_one_step"), &r.block));
    out
}

/// Runs every check the folder's files allow.
pub fn check_dir(dir: &Path) -> Result<Vec<Check>> {
    if !dir.is_dir() {
        return Err(anyhow!("{} is not a folder", dir.display()));
    }
    let mut out = Vec::new();
    let p = dir.join("rng_vectors.json");
    if p.exists() {
        out.extend(check_rng(&p)?);
    }
    let p = dir.join("resets.json");
    if p.exists() {
        out.extend(check_resets(&p)?);
    }
    let p = dir.join("coverage.json");
    if p.exists() {
        out.extend(check_coverage(&p)?);
    }
    if dir.join("render_cases.json").exists() {
        out.extend(check_renders(dir)?);
    }
    let mut trajs: Vec<_> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("traj_") && n.ends_with(".json"))
        .collect();
    trajs.sort();
    let mut all = BlockStats::default();
    for t in &trajs {
        let stem = t.trim_end_matches(".json");
        let gz = dir.join(format!("{stem}_obs96.u8.gz"));
        let r = check_traj(&dir.join(t), Some(&gz))?;
        out.extend(traj_checks(stem, &r));
        all.pos_err.extend(&r.block.pos_err);
        all.ang_err.extend(&r.block.ang_err);
        all.deep.extend(&r.block.deep);
        all.deep_pos_err.extend(&r.block.deep_pos_err);
        all.multi += r.block.multi;
        all.moving_pos_err.extend(&r.block.moving_pos_err);
        all.moving_ang_err.extend(&r.block.moving_ang_err);
    }
    if !trajs.is_empty() {
        out.push(block_line("all_trajectories.block_one_step", &all));
    }
    if out.is_empty() {
        return Err(anyhow!("{}: no golden file found", dir.display()));
    }
    Ok(out)
}

/// The angle as the state observation reports it.
pub fn obs_angle(a: f64) -> f64 {
    py_mod_2pi(a)
}
