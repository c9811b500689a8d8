//! The MPC expert: it solves fixed seeds, is deterministic, and respects the action interface.

use firmware_sim::expert::{run_episode, Expert, ExpertConfig, SplitMix64};
use firmware_sim::PushT;

#[test]
fn solves_fixed_seeds() {
    let cfg = ExpertConfig::default();
    // Seeds 0..4 and a few of the device loop's default range.
    for seed in [0u64, 1, 2, 3, 100_000, 100_001] {
        let ep = run_episode(&cfg, seed, 300);
        assert!(
            ep.success && ep.max_coverage > 0.95,
            "seed {seed}: {} steps, max coverage {:.3}",
            ep.steps,
            ep.max_coverage
        );
        // Replaying its actions open loop reproduces the episode (the simulator is deterministic).
        let mut env = PushT::new();
        env.reset(Some(seed));
        let mut last = None;
        for a in &ep.actions {
            assert!(a.iter().all(|v| (0.0..=512.0).contains(v)), "{a:?}");
            last = Some(env.step(*a));
        }
        let last = last.expect("at least one step");
        assert!(last.terminated);
        assert_eq!(last.coverage, ep.final_coverage);
    }
}

#[test]
fn deterministic_given_the_seed() {
    let cfg = ExpertConfig {
        samples: 12,
        iterations: 2,
        ..Default::default()
    };
    let a = run_episode(&cfg, 7, 15);
    let b = run_episode(&cfg, 7, 15);
    assert_eq!(a.actions, b.actions);
    let c = run_episode(&cfg, 8, 15);
    assert_ne!(a.actions, c.actions);
}

#[test]
fn one_decision_is_a_target_and_does_not_touch_the_env() {
    let mut env = PushT::new();
    env.reset(Some(3));
    let before = env.body_state();
    let mut ex = Expert::new(ExpertConfig::default(), 3);
    ex.reset(3);
    let d = ex.decide(&env);
    assert_eq!(env.body_state(), before);
    assert!(d
        .action
        .iter()
        .all(|v| v.is_finite() && (0.0..=512.0).contains(v)));
    assert_eq!(d.rollouts, 3 + 40 * 3);
    assert!(d.cost.is_finite());
}

#[test]
fn splitmix_normals_have_unit_moments() {
    let mut r = SplitMix64::new(1);
    let n = 20_000;
    let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
    let m = xs.iter().sum::<f64>() / n as f64;
    let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64;
    assert!(m.abs() < 0.03 && (v - 1.0).abs() < 0.05, "mean {m} var {v}");
}

#[test]
fn drives_the_device_loop() {
    use firmware_sim::device::{run, Driver, LoopConfig};
    let mut x = Expert::new(ExpertConfig::default(), 0);
    let cfg = LoopConfig {
        episodes: 2,
        seed: 100_000,
        deadline_us: 10_000_000,
        max_steps: 300,
        record_first_episode: false,
        first_action_waits: false,
    };
    let s = run(Driver::Expert(&mut x), &cfg).unwrap();
    assert_eq!(s.episodes.len(), 2);
    for (e, ep) in s.episodes.iter().enumerate() {
        assert!(ep.success, "episode {e}: max coverage {}", ep.max_coverage);
        // Same episode as the stand-alone runner (the loop re-seeds the expert per episode).
        let alone = run_episode(&ExpertConfig::default(), ep.seed, 300);
        assert_eq!(alone.steps, ep.steps);
        assert_eq!(alone.final_coverage, ep.final_coverage);
    }
    assert_eq!(s.latencies.control_step_us.len(), s.control_steps as usize);
}
