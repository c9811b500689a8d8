//! Environment behaviour: seeds, observations, episode end, determinism.

use firmware_sim::geom::{self, MAX_EPISODE_STEPS};
use firmware_sim::render::{Frame512, OBS};
use firmware_sim::PushT;

#[test]
fn seed0_reset_matches_spec_table() {
    let mut env = PushT::new();
    let o = env.reset(Some(0));
    assert_eq!(o[0..2], [390.0, 304.0]);
    assert!((o[2] - 241.542556).abs() < 1e-6 && (o[3] - 268.516974).abs() < 1e-6);
    assert!((o[4] - 3.399037).abs() < 1e-6);
    assert!((env.coverage() - 0.2658).abs() < 1e-4);
}

#[test]
fn docstring_legacy_state_mapping() {
    let mut env = PushT::new();
    let o = env.reset_to_state([0.0, 10.0, 20.0, 30.0, 1.0]);
    assert!(
        (o[2] - 57.866).abs() < 1e-3 && (o[3] - 50.686).abs() < 1e-3,
        "{o:?}"
    );
}

#[test]
fn unseeded_reset_continues_the_generator() {
    let mut a = PushT::new();
    a.reset(Some(7));
    let second = a.reset(None);
    let mut b = PushT::new();
    b.reset(Some(7));
    assert_eq!(b.reset(None), second);
    assert_ne!(second, {
        let mut c = PushT::new();
        c.reset(Some(7))
    });
}

#[test]
fn truncation_at_300_and_observation_shapes() {
    let mut env = PushT::new();
    env.reset(Some(3));
    let mut last = None;
    for k in 0..MAX_EPISODE_STEPS {
        let t = k as f64 * 0.1;
        let info = env.step([256.0 + 150.0 * t.cos(), 256.0 + 150.0 * t.sin()]);
        assert_eq!(info.truncated, k + 1 >= MAX_EPISODE_STEPS);
        assert!((0.0..=1.0).contains(&info.reward));
        assert_eq!(info.terminated, info.coverage > 0.95);
        assert_eq!(info.reward, geom::reward(info.coverage));
        last = Some(info);
    }
    assert!(last.unwrap().truncated);
    let es = env.env_state_obs();
    assert_eq!(es.agent_pos, env.agent_pos());
    let s = env.state_obs();
    assert!((0.0..2.0 * std::f64::consts::PI).contains(&s[4]));
    let mut frame = Frame512::new();
    let mut obs = [0u8; OBS * OBS * 3];
    let ap = env.pixels_agent_pos(&mut frame, &mut obs);
    assert_eq!(ap, env.agent_pos());
    assert!(obs.iter().any(|&p| p != 255));
}

#[test]
fn deterministic() {
    let run = || {
        let mut env = PushT::new();
        env.reset(Some(11));
        for k in 0..50 {
            env.step([100.0 + 5.0 * k as f64, 300.0]);
        }
        env.body_state()
    };
    assert_eq!(run(), run());
}

#[test]
fn fixed_action_circle_seed1_final_pose_matches_spec() {
    // §7 of the spec: 60 steps on the circle; seed 1 ends at (288.98, 474.54, 3.657).
    let mut env = PushT::new();
    env.reset(Some(1));
    for k in 0..60 {
        let a = 2.0 * std::f64::consts::PI * k as f64 / 60.0;
        env.step([256.0 + 150.0 * a.cos(), 256.0 + 150.0 * a.sin()]);
    }
    let o = env.state_obs();
    println!("{o:?}");
    assert!(
        (o[2] - 288.98).abs() < 0.5 && (o[3] - 474.54).abs() < 0.5 && (o[4] - 3.657).abs() < 0.02,
        "{o:?}"
    );
}
