//! The trained environment-state Push-T policy (`models/pusht-state/`) in the device loop: the
//! committed checkpoint converted as the main job converts it (f32, the f16 preset, i8 calibrated
//! on the committed demonstration states), a few held-out episodes each with a success count at
//! least the floor derived from the measured rate, bit-identical actions when run again, no heap
//! allocation during control; and policies that do not fit the simulator refused by name.

use firmware_sim::device::{self, check_policy_fits, CountingAlloc, Driver, LoopConfig};
use std::path::{Path, PathBuf};
use wrist_convert::quant::WeightType;
use wrist_convert::{convert_dir, AlignedBytes, ConvertOptions};
use wrist_runtime::Policy;

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

/// The allocation counter counts every thread while armed: one loop at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn blob(weights: WeightType) -> Vec<u8> {
    let mut o = ConvertOptions {
        weights,
        ..Default::default()
    };
    match weights {
        WeightType::F16 => o.keep_f32 = vec!["unet.down_modules".into()],
        WeightType::I8 => {
            o.calibrate = Some(
                wrist_convert::calibrate::read_calibration(
                    &repo().join("tests/fixtures/calib/pusht-state-demo128.safetensors"),
                )
                .unwrap(),
            )
        }
        WeightType::F32 => {}
    }
    convert_dir(&repo().join("models/pusht-state"), &o)
        .unwrap()
        .blob
}

/// Episodes of the success check: seeds 100000.. (held out: the demonstrations used seeds
/// 1000000..1000599), the first of the 200 of models/results/pusht-state-eval.json.
const EPISODES: usize = 20;
const SEED: u64 = 100_000;

/// The floor of successes in [`EPISODES`]: with the success rate p measured for the blob on
/// 200 held-out seeds (models/results/pusht-state-eval.json), the largest k with
/// P(Binomial(EPISODES, p) < k) ≤ 0.001. The same seeds on the same kernel path give the same
/// count every time; another kernel path's rounding may change single episodes, which a floor
/// this far below the mean absorbs, while a broken policy (a few percent) cannot reach it.
fn floor(p: f64) -> usize {
    let n = EPISODES;
    let binom = |k: usize| -> f64 {
        let mut c = 1.0f64;
        for i in 0..k {
            c = c * (n - i) as f64 / (i + 1) as f64;
        }
        c * p.powi(k as i32) * (1.0 - p).powi((n - k) as i32)
    };
    let mut below = 0.0;
    let mut k = 0;
    while k < n && below + binom(k) <= 0.001 {
        below += binom(k);
        k += 1;
    }
    k
}

/// The measured success rates (models/results/pusht-state-eval.json).
fn measured_rate(weights: WeightType) -> f64 {
    let r: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo().join("models/results/pusht-state-eval.json")).unwrap(),
    )
    .unwrap();
    let key = match weights {
        WeightType::F32 => "wrist f32",
        WeightType::F16 => "wrist f16",
        WeightType::I8 => "wrist i8",
    };
    r["evaluations"][key]["success_rate"]
        .as_f64()
        .unwrap_or_else(|| panic!("no {key} success_rate in the results"))
}

fn run(policy: &mut Policy<'_>, episodes: usize) -> device::Summary {
    let cfg = LoopConfig {
        episodes,
        seed: SEED,
        deadline_us: u64::MAX,
        max_steps: 300,
        record_first_episode: false,
        first_action_waits: false,
    };
    device::run(Driver::Policy(policy), &cfg).unwrap()
}

fn check(weights: WeightType) {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let b = AlignedBytes::from_slice(&blob(weights));
    let need = Policy::arena_bytes(b.as_slice()).unwrap();
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    check_policy_fits(p.config()).unwrap();
    let s = run(&mut p, EPISODES);
    let k = s.episodes.iter().filter(|e| e.success).count();
    let (rate, need) = (measured_rate(weights), floor(measured_rate(weights)));
    println!(
        "{weights:?}: {k}/{EPISODES} successes (measured rate {:.1} % → floor {need})",
        100.0 * rate
    );
    assert!(k >= need, "{weights:?}: {k} successes < {need}");
    assert_eq!(s.heap_allocations_during_control, 0);
    // the same episodes again, on the same policy and on a fresh one: the same actions
    let first = run(&mut p, 3).action_digest;
    assert_eq!(
        run(&mut p, 3).action_digest,
        first,
        "{weights:?}: not deterministic"
    );
    drop(p);
    let mut q = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    assert_eq!(
        run(&mut q, 3).action_digest,
        first,
        "{weights:?}: not deterministic"
    );
}

#[test]
fn trained_f32_succeeds_in_the_loop() {
    check(WeightType::F32);
}

#[test]
fn trained_f16_preset_succeeds_in_the_loop() {
    check(WeightType::F16);
}

#[test]
fn trained_calibrated_i8_succeeds_in_the_loop() {
    check(WeightType::I8);
}

#[test]
fn floor_is_a_binomial_lower_tail() {
    // p = 0: nothing is required; p = 1: every episode
    assert_eq!(floor(0.0), 0);
    assert_eq!(floor(1.0), EPISODES);
    // p = 0.7 over 20: P(X < 8) = 0.00128 > 0.001 ≥ P(X < 7) = 0.00026
    assert_eq!(floor(0.7), 7);
}

#[test]
fn policies_that_do_not_fit_the_simulator_are_refused_by_name() {
    // allocates (conversions): not while a loop counts allocations
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let b = AlignedBytes::from_slice(&blob(WeightType::F32));
    let parsed = wrist_runtime::blob::Blob::parse(b.as_slice()).unwrap();
    let m = parsed.header.model.clone();
    assert_eq!(m.env_state_dim, 16);
    check_policy_fits(&m).unwrap();
    let mut bad = m.clone();
    bad.env_state_dim = 10;
    let e = check_policy_fits(&bad).unwrap_err();
    assert!(
        e.contains("environment state has 10 values") && e.contains("16"),
        "{e}"
    );
    let mut bad = m.clone();
    bad.state_dim = 6;
    bad.action_dim = 6;
    let e = check_policy_fits(&bad).unwrap_err();
    assert!(
        e.contains("state has 6 values") && e.contains("action has 6 values"),
        "{e}"
    );
    // the image policy of the main job fits too (no environment state)
    let tmp = tempfile::tempdir().unwrap();
    wrist_convert::wgen::synth_pusht_checkpoint(tmp.path(), &[8, 16], 3).unwrap();
    let img = convert_dir(tmp.path(), &ConvertOptions::default())
        .unwrap()
        .blob;
    let parsed = wrist_runtime::blob::Blob::parse(&img).unwrap();
    assert_eq!(parsed.header.model.env_state_dim, 0);
    check_policy_fits(&parsed.header.model).unwrap();
}

/// `firmware-sim --checkpoint` runs the environment-state loop: a checkpoint without an
/// environment state is refused with a message that says so, before any episode.
#[test]
fn an_image_checkpoint_is_refused_by_the_environment_state_loop() {
    // allocates (conversions): not while a loop counts allocations
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    wrist_convert::wgen::synth_pusht_checkpoint(tmp.path(), &[8, 16], 3).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args([
            "--checkpoint",
            tmp.path().to_str().unwrap(),
            "--episodes",
            "1",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("takes no environment state"), "{err}");
    assert!(!String::from_utf8_lossy(&o.stdout).contains("episode seed"));
}

/// DAgger relabelling: every frame's action is what the demonstration-mode expert commands from
/// that state (its step bound starting from the target executed before), the simulator follows
/// the policy; with beta = 1 the loop is the expert's own episode.
#[test]
fn dagger_labels_are_the_experts_decisions_on_the_policys_states() {
    use firmware_sim::dagger::relabel_episode;
    use firmware_sim::expert::{run_episode, Expert, ExpertConfig};
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let b = AlignedBytes::from_slice(&blob(WeightType::F32));
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
    let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    let cfg = ExpertConfig::demo();
    let seed = 2_000_000;
    let ep = relabel_episode(&mut p, &cfg, seed, 12, 0.0).unwrap();
    assert_eq!(ep.episode.frames.len(), 12);
    assert_eq!(ep.expert_steps, 0);
    // replay: the same expert on the states the executed targets lead to gives the labels
    let mut env = firmware_sim::PushT::new();
    env.reset(Some(seed));
    let mut x = Expert::new(cfg, seed);
    x.reset(seed);
    for (f, a) in ep.episode.frames.iter().zip(&ep.executed) {
        let label = x.act(&env);
        assert_eq!(f.action, [label[0] as f32, label[1] as f32]);
        assert_eq!(f.state, {
            let s = env.agent_pos();
            [s[0] as f32, s[1] as f32]
        });
        x.set_prev(*a);
        env.step(*a);
    }
    // the policy's targets are not the expert's (else nothing was relabelled)
    assert!(ep.mean_disagreement > 0.0);
    // beta = 1: the expert acts at every step, as in its own episode
    let all = relabel_episode(&mut p, &cfg, seed, 12, 1.0).unwrap();
    assert_eq!(all.expert_steps, 12);
    let own = run_episode(&cfg, seed, 12);
    assert_eq!(all.executed, own.actions);
}
