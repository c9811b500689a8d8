//! A measurement harness, not a test: the action, chunk and feature errors of f16/i8 blobs
//! against the f32 path on a golden case, for chosen `--keep-f32` overrides.
//! `CASE=pusht-small W=i8 KEEPS=';unet.final_conv.' cargo test --release -p wrist-tests --test quant_measure -- --ignored --nocapture`
//! (KEEPS: ';'-separated override sets, each ','-separated prefixes; the empty set is all-quantised).
use wrist_convert::quant::WeightType;
use wrist_convert::{convert_dir, rollout, verify, ConvertOptions};
use wrist_tests::materialize;

#[test]
#[ignore]
fn measure() {
    let case = std::env::var("CASE").unwrap_or("pusht-small".into());
    let c = materialize(&case).unwrap();
    let io = rollout::read_inputs(&c.io_path()).unwrap();
    let conv = |w, keep: &[&str]| {
        convert_dir(
            &c.model_dir(),
            &ConvertOptions {
                ddim_steps: io.ddim_steps,
                weights: w,
                keep_f32: keep.iter().map(|s| s.to_string()).collect(),
            },
        )
        .unwrap()
        .blob
    };
    let f = conv(WeightType::F32, &[]);
    let blocks: Vec<String> = std::env::var("KEEPS")
        .unwrap_or_default()
        .split(';')
        .map(|s| s.to_string())
        .collect();
    let w = if std::env::var("W").as_deref() == Ok("f16") {
        WeightType::F16
    } else {
        WeightType::I8
    };
    {
        for kk in &blocks {
            let keep: Vec<&str> = kk.split(',').filter(|x| !x.is_empty()).collect();
            let keep = &keep[..];
            let v = verify::verify(&conv(w, keep), &f, &io).unwrap();
            println!("{case} {w:?} keep {keep:?}: features {:.2e} chunk {:.2e} action {:.3} px size {:.1}%", v.features, v.chunk, v.action_px, 100.0 * v.bytes.0 as f64 / v.bytes.1 as f64);
        }
    }
}
