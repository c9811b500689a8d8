//! `firmware-sim nc-report`: neural-collapse metrics of a policy's encoder features over RePo
//! classes of Push-T episodes, for one blob or the change between two.
//!
//! Episodes are driven by the MPC expert ([`crate::expert`]), the scripted mover
//! ([`crate::scripted::scripted_action`]) or the first blob's policy. At every `every`-th step the
//! 96×96 observation is encoded by each blob's encoder ([`wrist_runtime::Policy::encode_frame`],
//! the per-frame feature vector the UNet is conditioned on) and labelled goal- and action-based
//! ([`crate::repo`]); both blobs see the same frames. The metrics ([`crate::nc`]) are
//! computed per labelling and class count (8, 64, 216). `--plots` draws, per blob, labelling and
//! class count, the centred class means projected on their top two principal components.

use crate::env::PushT;
use crate::expert::{Expert, ExpertConfig};
use crate::media::Canvas;
use crate::nc::{storage_len, NcAccumulator, NcError, NcMetrics, MIN_CLASS_SAMPLES};
use crate::render::{Frame512, Obs96};
use crate::repo::{self, Labelling, BINS_PER_AXIS};
use crate::scripted::scripted_action;
use anyhow::{anyhow, bail, Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use wrist_convert::{AlignedBytes, Progress};
use wrist_runtime::{Observation, Policy};

/// Who drives the episodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NcDriver {
    /// The MPC expert (cross-entropy method on the simulator).
    Expert,
    /// The scripted "push the block towards the goal" mover.
    Scripted,
    /// The policy of `--blob` on the runtime.
    Policy,
}

/// `firmware-sim nc-report` arguments.
#[derive(clap::Args, Clone, Debug)]
pub struct NcReportArgs {
    /// Policy blob whose encoder features are measured.
    #[arg(long)]
    pub blob: PathBuf,
    /// A second blob of the same configuration: its metrics on the same frames and the change.
    #[arg(long)]
    pub compare: Option<PathBuf>,
    /// Episodes (episode i uses seed + i).
    #[arg(long, default_value_t = 5)]
    pub episodes: usize,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 100_000)]
    pub seed: u64,
    /// Who drives the episodes.
    #[arg(long, value_enum, default_value_t = NcDriver::Expert)]
    pub driver: NcDriver,
    /// Step limit per episode.
    #[arg(long, default_value_t = 300)]
    pub max_steps: u32,
    /// Encode and label every k-th step (the encoder is the cost).
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// Worker threads (episodes in parallel; 0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Write PNG plots of the centred class means (PCA, top 2 components) into this folder.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Write the metrics as JSON.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Only drive and label (no encoder): print the label quantiles the bin edges come from.
    #[arg(long)]
    pub labels_only: bool,
}

/// One labelled sample: the features of each blob, and both relative poses.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Encoder features, one vector per blob.
    pub features: Vec<Vec<f32>>,
    /// Goal-based relative pose.
    pub goal: [f64; 3],
    /// Action-based pose change.
    pub action: [f64; 3],
}

impl Sample {
    fn rel(&self, l: Labelling) -> [f64; 3] {
        match l {
            Labelling::Goal => self.goal,
            Labelling::Action => self.action,
        }
    }
}

/// Metrics of one blob, labelling and class count.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    /// Blob index (0: `--blob`, 1: `--compare`).
    pub blob: usize,
    /// `goal` or `action`.
    pub labelling: &'static str,
    /// Classes (bins³).
    pub classes: usize,
    /// Classes with ≥ 2 samples.
    pub used: usize,
    /// CDNV, STDNorm, STDAngle, NC loss (NaN when fewer than 2 classes are usable).
    pub cdnv: f64,
    /// STDNorm.
    pub std_norm: f64,
    /// STDAngle.
    pub std_angle: f64,
    /// NC loss.
    pub nc_loss: f64,
}

struct Loaded {
    path: PathBuf,
    bytes: AlignedBytes,
}

fn load(path: &Path) -> Result<Loaded> {
    let bytes = AlignedBytes::read(path).with_context(|| format!("reading {}", path.display()))?;
    Policy::arena_bytes(bytes.as_slice()).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    Ok(Loaded {
        path: path.to_path_buf(),
        bytes,
    })
}

/// Runs one episode and returns its labelled samples (features from every blob).
pub fn episode_samples(
    blobs: &[&[u8]],
    driver: NcDriver,
    seed: u64,
    max_steps: u32,
    every: usize,
    encode: bool,
) -> Result<Vec<Sample>> {
    let mut arenas: Vec<AlignedBytes> = blobs
        .iter()
        .map(|b| Policy::arena_bytes(b).map(AlignedBytes::zeroed))
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow!("{e}"))?;
    let (first, rest) = arenas.split_first_mut().expect("at least one blob");
    let mut encoders =
        vec![Policy::new(blobs[0], first.as_mut_slice()).map_err(|e| anyhow!("{e}"))?];
    for (b, a) in blobs[1..].iter().zip(rest.iter_mut()) {
        encoders.push(Policy::new(b, a.as_mut_slice()).map_err(|e| anyhow!("{e}"))?);
    }
    let horizon = encoders[0].config().n_action_steps as usize;
    // The driving policy has its own arena: encoding a frame for the report must not touch the
    // driver's queues and cached features.
    let mut drive_arena;
    let mut policy = match driver {
        NcDriver::Policy => {
            drive_arena =
                AlignedBytes::zeroed(Policy::arena_bytes(blobs[0]).map_err(|e| anyhow!("{e}"))?);
            let mut p =
                Policy::new(blobs[0], drive_arena.as_mut_slice()).map_err(|e| anyhow!("{e}"))?;
            p.reset();
            p.set_seed(seed);
            Some(p)
        }
        _ => None,
    };
    let mut expert = (driver == NcDriver::Expert).then(|| {
        let mut e = Expert::new(ExpertConfig::default(), seed);
        e.reset(seed);
        e
    });
    let mut env = PushT::new();
    env.reset(Some(seed));
    let mut frame = Frame512::new();
    let mut obs: Obs96 = [0; 96 * 96 * 3];
    let mut poses = vec![repo::block_pose(&env)];
    let mut contact = vec![repo::in_contact(&env)];
    let mut feats: Vec<(usize, Vec<Vec<f32>>)> = Vec::new();
    let mut act = [0.0f32; 2];
    for t in 0..max_steps as usize {
        let agent = env.pixels_agent_pos(&mut frame, &mut obs);
        if t % every.max(1) == 0 {
            let mut f = Vec::with_capacity(encoders.len());
            for e in encoders.iter_mut().filter(|_| encode) {
                let mut out = vec![0.0f32; e.config().feature_dim()];
                e.encode_frame(&obs, &mut out)
                    .map_err(|e| anyhow!("encoder: {e}"))?;
                f.push(out);
            }
            feats.push((t, f));
        }
        let target = if let Some(p) = policy.as_mut() {
            let state = [agent[0] as f32, agent[1] as f32];
            p.select_action(
                &Observation {
                    images: &[&obs],
                    state: &state,
                    env_state: &[],
                },
                None,
                &mut act,
            )
            .map_err(|e| anyhow!("policy: {e}"))?;
            [act[0] as f64, act[1] as f64]
        } else if let Some(e) = expert.as_mut() {
            e.act(&env)
        } else {
            scripted_action(&env)
        };
        let info = env.step(target);
        poses.push(repo::block_pose(&env));
        contact.push(repo::in_contact(&env));
        if info.terminated {
            break;
        }
    }
    Ok(feats
        .into_iter()
        .map(|(t, features)| {
            let e = repo::push_end(&contact, t, horizon);
            Sample {
                features,
                goal: repo::goal_relative(poses[t]),
                action: repo::push_delta(poses[t], poses[e]),
            }
        })
        .collect())
}

/// Drives the episodes (in parallel, results in seed order).
pub fn collect(blobs: &[&[u8]], a: &NcReportArgs) -> Result<Vec<Sample>> {
    collect_with_progress(blobs, a, Progress::Hidden)
}

/// [`collect`], with a progress bar over the episodes per [`Progress`].
pub fn collect_with_progress(
    blobs: &[&[u8]],
    a: &NcReportArgs,
    progress: Progress,
) -> Result<Vec<Sample>> {
    let seeds: Vec<u64> = (0..a.episodes as u64).map(|i| a.seed + i).collect();
    let threads = crate::expert::threads_or_all(a.threads).clamp(1, seeds.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let bar = progress.bar(seeds.len() as u64, "episodes");
    let out: std::sync::Mutex<Vec<Option<Result<Vec<Sample>>>>> =
        std::sync::Mutex::new((0..seeds.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if i >= seeds.len() {
                    break;
                }
                let r = episode_samples(
                    blobs,
                    a.driver,
                    seeds[i],
                    a.max_steps,
                    a.every,
                    !a.labels_only,
                );
                out.lock().expect("results lock")[i] = Some(r);
                bar.inc(1);
            });
        }
    });
    bar.finish_and_clear();
    let mut all = Vec::new();
    for r in out.into_inner().expect("results lock") {
        all.extend(r.expect("episode ran")?);
    }
    Ok(all)
}

/// NC metrics (or why there are none) and the centred means of the used classes, by class.
pub type Measured = (Result<NcMetrics, NcError>, Vec<Vec<f64>>, Vec<usize>);

/// The metrics of blob `b`'s features, labelling `l`, `bins` per axis, with the centred class
/// means of the used classes (≥ 2 samples) and their class numbers (for the plots).
pub fn measure(samples: &[Sample], b: usize, l: Labelling, bins: usize) -> Result<Measured> {
    let classes = bins * bins * bins;
    let dim = samples.first().map(|s| s.features[b].len()).unwrap_or(1);
    let mut store = vec![0.0; storage_len(classes, dim)];
    let mut acc = NcAccumulator::new(classes, dim, &mut store).map_err(|e| anyhow!("{e}"))?;
    for s in samples {
        acc.push(repo::class_of(s.rel(l), l, bins), &s.features[b])
            .map_err(|e| anyhow!("{e}"))?;
    }
    let g = acc.global_mean();
    let mut means = Vec::new();
    let mut ids = Vec::new();
    for c in 0..classes {
        if acc.count(c) >= MIN_CLASS_SAMPLES {
            let m = acc.class_mean(c).expect("non-empty class");
            means.push(m.iter().zip(g).map(|(m, g)| m - g).collect());
            ids.push(c);
        }
    }
    Ok((acc.metrics(), means, ids))
}

fn row(b: usize, l: Labelling, bins: usize, m: &Result<NcMetrics, NcError>, used: usize) -> Row {
    let (c, n, a, loss) = match m {
        Ok(m) => (m.cdnv, m.std_norm, m.std_angle, m.nc_loss),
        Err(_) => (f64::NAN, f64::NAN, f64::NAN, f64::NAN),
    };
    Row {
        blob: b,
        labelling: l.name(),
        classes: bins * bins * bins,
        used,
        cdnv: c,
        std_norm: n,
        std_angle: a,
        nc_loss: loss,
    }
}

/// Top-2 principal coordinates of the rows (through the Gram matrix, power iteration with deflation).
pub fn pca2(rows: &[Vec<f64>]) -> Vec<[f64; 2]> {
    let k = rows.len();
    let mut g = vec![0.0; k * k];
    for i in 0..k {
        for j in 0..k {
            g[i * k + j] = rows[i].iter().zip(&rows[j]).map(|(a, b)| a * b).sum();
        }
    }
    let mut out = vec![[0.0; 2]; k];
    for comp in 0..2 {
        let mut v: Vec<f64> = (0..k)
            .map(|i| 1.0 + 0.01 * (i as f64 + 1.0).sin())
            .collect();
        let mut lambda = 0.0;
        for _ in 0..2000 {
            let w: Vec<f64> = (0..k)
                .map(|i| (0..k).map(|j| g[i * k + j] * v[j]).sum())
                .collect();
            let n = w.iter().map(|x| x * x).sum::<f64>().sqrt();
            if n == 0.0 {
                break;
            }
            lambda = n;
            v = w.iter().map(|x| x / n).collect();
        }
        for (o, vi) in out.iter_mut().zip(&v) {
            o[comp] = vi * lambda.sqrt();
        }
        for i in 0..k {
            for j in 0..k {
                g[i * k + j] -= lambda * v[i] * v[j];
            }
        }
    }
    out
}

const PALETTE: [[u8; 3]; 8] = [
    [230, 25, 75],
    [60, 180, 75],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 200, 200],
    [240, 50, 230],
    [128, 128, 0],
];

/// The sign class (0..8) of a class among `bins³`.
pub fn sign_class(c: usize, bins: usize) -> usize {
    let h = bins / 2;
    let f = [c / (bins * bins) / h, c / bins % bins / h, c % bins / h];
    (f[0] * 2 + f[1]) * 2 + f[2]
}

/// PNG of the projected centred class means: a line from the origin to each class mean, coloured
/// by its sign class; class numbers written for 8 classes.
pub fn plot_means(path: &Path, pts: &[[f64; 2]], ids: &[usize], bins: usize) -> Result<()> {
    let s = 480i64;
    let mut c = Canvas::new(s as usize, s as usize);
    let grey = [200, 200, 200];
    c.line(0, s / 2, s - 1, s / 2, grey);
    c.line(s / 2, 0, s / 2, s - 1, grey);
    let r = pts
        .iter()
        .map(|p| p[0].abs().max(p[1].abs()))
        .fold(0.0f64, f64::max)
        .max(1e-300);
    let scale = (s as f64 / 2.0 - 24.0) / r;
    for (p, &id) in pts.iter().zip(ids) {
        let col = PALETTE[sign_class(id, bins)];
        let (x, y) = (s / 2 + (p[0] * scale) as i64, s / 2 - (p[1] * scale) as i64);
        c.line(s / 2, s / 2, x, y, col);
        c.rect(x - 2, y - 2, x + 2, y + 2, col);
        if bins == 2 {
            c.text(x + 5, y - 5, &id.to_string(), col);
        }
    }
    c.save(path)
}

fn f(v: f64) -> String {
    if v.is_nan() {
        "—".into()
    } else if v.is_infinite() {
        "inf".into()
    } else {
        format!("{v:.4}")
    }
}

/// `firmware-sim nc-report`.
pub fn run_cli(a: &NcReportArgs) -> Result<()> {
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let mut loaded = vec![load(&a.blob)?];
    if let Some(p) = &a.compare {
        loaded.push(load(p)?);
    }
    let mut arena = AlignedBytes::zeroed(
        Policy::arena_bytes(loaded[0].bytes.as_slice()).map_err(|e| anyhow!("{e}"))?,
    );
    let p0 = Policy::new(loaded[0].bytes.as_slice(), arena.as_mut_slice())
        .map_err(|e| anyhow!("{}: {e}", a.blob.display()))?;
    let (frame0, dim0) = (p0.plan().frame_len, p0.config().feature_dim());
    let horizon = p0.config().n_action_steps;
    drop(p0);
    for l in &loaded[1..] {
        let mut ar = AlignedBytes::zeroed(
            Policy::arena_bytes(l.bytes.as_slice()).map_err(|e| anyhow!("{e}"))?,
        );
        let p = Policy::new(l.bytes.as_slice(), ar.as_mut_slice())
            .map_err(|e| anyhow!("{}: {e}", l.path.display()))?;
        if p.plan().frame_len != frame0 || p.config().feature_dim() != dim0 {
            bail!(
                "{} has another image size or feature dimension than {}",
                l.path.display(),
                a.blob.display()
            );
        }
    }
    let blobs: Vec<&[u8]> = loaded.iter().map(|l| l.bytes.as_slice()).collect();
    let t0 = std::time::Instant::now();
    let samples = collect_with_progress(&blobs, a, Progress::Terminal)?;
    let secs = t0.elapsed().as_secs_f64();
    let mut o = String::new();
    let _ = writeln!(
        o,
        "nc-report: driver {:?}, {} episodes (seeds {}..={}), {} samples (every {} step), {} features per frame, push horizon {} steps, {:.0} s",
        a.driver,
        a.episodes,
        a.seed,
        a.seed + a.episodes as u64 - 1,
        samples.len(),
        a.every.max(1),
        dim0,
        horizon,
        secs
    );
    for (i, l) in loaded.iter().enumerate() {
        let _ = writeln!(o, "blob {}: {}", ["A", "B"][i], l.path.display());
    }
    for lab in Labelling::ALL {
        let v: Vec<[f64; 3]> = samples.iter().map(|s| s.rel(lab)).collect();
        let xy: Vec<f64> = v.iter().flat_map(|r| [r[0], r[1]]).collect();
        let th: Vec<f64> = v.iter().map(|r| r[2]).collect();
        let q = |v: &[f64], p| repo::abs_quantile(v, p);
        let nz = |v: &[f64]| {
            v.iter()
                .copied()
                .filter(|x| x.abs() > 1e-9)
                .collect::<Vec<f64>>()
        };
        let (xy_nz, th_nz) = (nz(&xy), nz(&th));
        for (what, xy, th) in [("", &xy, &th), (" (nonzero values only)", &xy_nz, &th_nz)] {
            let _ = writeln!(
                o,
                "{} labels{what}: |x|,|y| median {:.2} terciles {:.2} {:.2} px; |θ| median {:.4} terciles {:.4} {:.4} rad",
                lab.name(),
                q(xy, 0.5),
                q(xy, 1.0 / 3.0),
                q(xy, 2.0 / 3.0),
                q(th, 0.5),
                q(th, 1.0 / 3.0),
                q(th, 2.0 / 3.0)
            );
        }
        let still = v
            .iter()
            .filter(|r| r.iter().all(|x| x.abs() <= 1e-9))
            .count();
        let _ = writeln!(
            o,
            "{} labels: {still} of {} samples are exactly (0, 0, 0)",
            lab.name(),
            v.len()
        );
    }
    if a.labels_only {
        print!("{o}");
        return Ok(());
    }
    let mut rows = Vec::new();
    if let Some(d) = &a.plots {
        std::fs::create_dir_all(d)?;
    }
    for b in 0..loaded.len() {
        for lab in Labelling::ALL {
            for bins in BINS_PER_AXIS {
                let (m, means, ids) = measure(&samples, b, lab, bins)?;
                rows.push(row(b, lab, bins, &m, ids.len()));
                if let Some(d) = &a.plots {
                    if ids.len() >= 2 {
                        let p = d.join(format!(
                            "nc_{}_{}_{}.png",
                            ["a", "b"][b],
                            lab.name(),
                            bins * bins * bins
                        ));
                        plot_means(&p, &pca2(&means), &ids, bins)?;
                    }
                }
            }
        }
    }
    let _ = writeln!(
        o,
        "{:<5} {:<7} {:>7} {:>5} {:>10} {:>9} {:>9} {:>9}",
        "blob", "labels", "classes", "used", "CDNV", "STDNorm", "STDAngle", "NC loss"
    );
    for r in &rows {
        let _ = writeln!(
            o,
            "{:<5} {:<7} {:>7} {:>5} {:>10} {:>9} {:>9} {:>9}",
            ["A", "B"][r.blob],
            r.labelling,
            r.classes,
            r.used,
            f(r.cdnv),
            f(r.std_norm),
            f(r.std_angle),
            f(r.nc_loss)
        );
    }
    if loaded.len() == 2 {
        let n = rows.len() / 2;
        let _ = writeln!(o, "change B − A (relative to A):");
        let _ = writeln!(
            o,
            "{:<7} {:>7} {:>20} {:>20} {:>20} {:>20}",
            "labels", "classes", "ΔCDNV", "ΔSTDNorm", "ΔSTDAngle", "ΔNC loss"
        );
        let d = |x: f64, y: f64| format!("{:+.4} ({:+.1}%)", y - x, 100.0 * (y - x) / x);
        for (ra, rb) in rows[..n].iter().zip(&rows[n..]) {
            let _ = writeln!(
                o,
                "{:<7} {:>7} {:>20} {:>20} {:>20} {:>20}",
                ra.labelling,
                ra.classes,
                d(ra.cdnv, rb.cdnv),
                d(ra.std_norm, rb.std_norm),
                d(ra.std_angle, rb.std_angle),
                d(ra.nc_loss, rb.nc_loss)
            );
        }
    }
    print!("{o}");
    if let Some(p) = &a.report {
        std::fs::write(p, serde_json::to_string_pretty(&rows)?)?;
        println!("report → {}", p.display());
    }
    if let Some(d) = &a.plots {
        println!("plots → {}", d.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pca2_recovers_planar_coordinates() {
        // Points in the plane spanned by two orthogonal directions of R^4 keep their distances.
        let p = [[3.0, 0.0], [-3.0, 0.5], [0.0, -1.0], [0.0, 0.5]];
        let (u, w) = ([0.6, 0.8, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]);
        let rows: Vec<Vec<f64>> = p
            .iter()
            .map(|q| (0..4).map(|i| q[0] * u[i] + q[1] * w[i]).collect())
            .collect();
        let c = pca2(&rows);
        for i in 0..4 {
            for j in 0..4 {
                let d = |a: [f64; 2], b: [f64; 2]| {
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
                };
                assert!((d(c[i], c[j]) - d(p[i], p[j])).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn sign_class_coarsens() {
        assert_eq!(sign_class(0, 2), 0);
        assert_eq!(sign_class(7, 2), 7);
        assert_eq!(sign_class(215, 6), 7);
        assert_eq!(sign_class(35, 4), 0b101);
    }
}
