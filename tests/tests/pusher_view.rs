//! The simulator's pusher-centred second view against gym-pusht's: the two-camera golden cases'
//! frames were rendered by gym-pusht 0.1.8 (camera 0 the 96×96 `pixels`, camera 1 the
//! generator's pusher-centred view). Replaying the recorded episode (reset seed, the mover's
//! actions) in firmware-sim's Push-T gives both views byte for byte while the simulated state
//! stays gym-pusht's (the scene frames equal); the physics can part ways after a contact
//! (docs/simulator.md), and from there on the frames are not compared.

use firmware_sim::env::PushT;
use firmware_sim::render::{Frame512, Obs96, OBS};

#[test]
fn pusher_view_matches_gym_pusht_frames() {
    let mut compared = 0;
    for case in ["two-cameras", "two-cameras-separate"] {
        let dir = wrist_tests::policy_fixtures().join(case);
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
        let bytes = std::fs::read(dir.join("io.safetensors")).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let img = st.tensor("obs.image").unwrap();
        let (s_n, cams) = (img.shape()[0], img.shape()[1]);
        assert_eq!((cams, img.shape()[2], img.shape()[3]), (2, OBS, OBS));
        let fl = OBS * OBS * 3;
        let actions = meta["frames"]["mover_actions"].as_array().unwrap();
        let mut env = PushT::new();
        env.reset(Some(meta["env_seed"].as_u64().unwrap()));
        let mut frame = Frame512::new();
        let (mut scene, mut near): (Box<Obs96>, Box<Obs96>) =
            (Box::new([0; OBS * OBS * 3]), Box::new([0; OBS * OBS * 3]));
        for s in 0..s_n {
            env.pixels(&mut frame, &mut scene);
            env.pusher_view(&frame, &mut near);
            let want = |c: usize| &img.data()[(s * 2 + c) * fl..(s * 2 + c + 1) * fl];
            if scene[..] != *want(0) {
                println!("{case}: the simulation parts from gym-pusht's at step {s}");
                break;
            }
            compared += 1;
            let diff = near.iter().zip(want(1)).filter(|(a, b)| a != b).count();
            assert_eq!(
                diff, 0,
                "{case} step {s}: pusher view differs in {diff} bytes"
            );
            match actions.get(s) {
                Some(a) if s + 1 < s_n => {
                    env.step([a[0].as_f64().unwrap(), a[1].as_f64().unwrap()]);
                }
                _ => {}
            }
        }
    }
    println!("{compared} steps compared, both views byte-identical");
    // two-cameras replays whole (16 steps); two-cameras-separate until its step 6
    assert!(compared >= 16, "only {compared} steps compared");
}
