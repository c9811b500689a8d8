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

/// The demonstration mode: every commanded target moves at most `max_step_px` from the previous
/// one (the first from the pusher's start) and lies within `max_lead_px` of the pusher when it
/// is chosen, and the mode still solves (the seeds are ones it solves within the step limit).
#[test]
fn demo_mode_bounds_every_target_and_still_solves() {
    let cfg = ExpertConfig::demo();
    assert!(cfg.bounded() && cfg.max_step_px < 30.0 && cfg.max_lead_px < 60.0);
    let d = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    for seed in [1_000_000u64, 100_000] {
        let ep = run_episode(&cfg, seed, 300);
        assert!(
            ep.success,
            "seed {seed}: max coverage {:.3}",
            ep.max_coverage
        );
        assert_eq!(ep.actions.len(), ep.agent.len());
        let mut prev = ep.agent[0];
        for (a, p) in ep.actions.iter().zip(&ep.agent) {
            assert!(
                d(*a, prev) <= cfg.max_step_px + 1e-9,
                "step {:.3}",
                d(*a, prev)
            );
            assert!(d(*a, *p) <= cfg.max_lead_px + 1e-9, "lead {:.3}", d(*a, *p));
            prev = *a;
        }
        // far gentler than the default mode's targets (mean lead 105 px, change 74 px per step)
        let s = firmware_sim::expert::action_stats(std::slice::from_ref(&ep));
        assert!(s.lead_mean < 40.0 && s.step_mean < 20.0, "{s:?}");
    }
}

/// The projection: a step bound, then a lead bound, then the window.
#[test]
fn projection_scales_offsets_to_the_bounds() {
    let cfg = ExpertConfig {
        max_step_px: 10.0,
        max_lead_px: 30.0,
        ..ExpertConfig::default()
    };
    // inside both bounds: unchanged
    assert_eq!(
        cfg.project([105.0, 100.0], [100.0, 100.0], [100.0, 100.0]),
        [105.0, 100.0]
    );
    // too far from the previous target: 10 px towards it
    assert_eq!(
        cfg.project([200.0, 100.0], [100.0, 100.0], [100.0, 100.0]),
        [110.0, 100.0]
    );
    // within the step but too far ahead of the pusher: pulled to 30 px of it
    assert_eq!(
        cfg.project([140.0, 100.0], [135.0, 100.0], [100.0, 100.0]),
        [130.0, 100.0]
    );
    // clipped to the window
    assert_eq!(
        cfg.project([-5.0, 3.0], [-1.0, 3.0], [5.0, 3.0]),
        [0.0, 3.0]
    );
    // the default mode projects nothing
    assert!(!ExpertConfig::default().bounded());
}
