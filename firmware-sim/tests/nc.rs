//! `firmware_sim::nc` against the numpy reference (`tests/reference/nc_reference.py`, fixture
//! `tests/fixtures/nc/nc_cases.json`): equal to 1e-6 relative, 1e-9 absolute where the reference is 0.

use firmware_sim::nc::{storage_len, NcAccumulator, NcMetrics};
use serde_json::Value;

fn fixture() -> Value {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/fixtures/nc/nc_cases.json"
    );
    serde_json::from_str(&std::fs::read_to_string(p).expect("read the NC fixture")).expect("json")
}

fn close(name: &str, what: &str, got: f64, want: f64) {
    let ok = if want == 0.0 {
        got.abs() <= 1e-9
    } else {
        ((got - want) / want).abs() <= 1e-6
    };
    assert!(ok, "{name}: {what} = {got:e}, reference {want:e}");
}

fn run_case(c: &Value, f32_path: bool) -> NcMetrics {
    let classes = c["classes"].as_u64().unwrap() as usize;
    let dim = c["dim"].as_u64().unwrap() as usize;
    let mut store = vec![0.0; storage_len(classes, dim)];
    let mut acc = NcAccumulator::new(classes, dim, &mut store).unwrap();
    let labels = c["labels"].as_array().unwrap();
    let feats = c["features"].as_array().unwrap();
    assert_eq!(labels.len(), feats.len());
    for (l, f) in labels.iter().zip(feats) {
        let x: Vec<f64> = f
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let class = l.as_u64().unwrap() as usize;
        if f32_path {
            let x32: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            assert!(
                x32.iter().zip(&x).all(|(a, b)| *a as f64 == *b),
                "fixture features are f32 values"
            );
            acc.push(class, &x32).unwrap();
        } else {
            acc.push_f64(class, &x).unwrap();
        }
    }
    acc.metrics().unwrap()
}

#[test]
fn metrics_equal_the_numpy_reference() {
    let fx = fixture();
    let cases = fx["cases"].as_array().unwrap();
    assert!(cases.len() >= 4);
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let e = &c["expected"];
        for f32_path in [true, false] {
            let m = run_case(c, f32_path);
            close(name, "CDNV", m.cdnv, e["cdnv"].as_f64().unwrap());
            close(name, "STDNorm", m.std_norm, e["std_norm"].as_f64().unwrap());
            close(
                name,
                "STDAngle",
                m.std_angle,
                e["std_angle"].as_f64().unwrap(),
            );
            close(name, "NC loss", m.nc_loss, e["nc_loss"].as_f64().unwrap());
            assert_eq!(m.classes as u64, e["classes"].as_u64().unwrap(), "{name}");
            assert_eq!(
                m.singleton_classes as u64,
                e["singleton_classes"].as_u64().unwrap(),
                "{name}"
            );
            assert_eq!(m.samples, e["samples"].as_u64().unwrap(), "{name}");
        }
    }
}

#[test]
fn the_collapsed_case_is_zero_and_the_others_are_not() {
    let fx = fixture();
    for c in fx["cases"].as_array().unwrap() {
        let m = run_case(c, true);
        if c["name"] == "collapsed_simplex_etf" {
            assert!(m.cdnv.abs() <= 1e-9 && m.std_norm.abs() <= 1e-9 && m.std_angle.abs() <= 1e-9);
        } else {
            assert!(m.cdnv > 1e-3 && m.std_norm > 1e-3 && m.std_angle > 1e-3);
        }
    }
}

#[test]
fn sample_order_does_not_change_the_metrics_beyond_rounding() {
    let fx = fixture();
    let c = &fx["cases"][3];
    let classes = c["classes"].as_u64().unwrap() as usize;
    let dim = c["dim"].as_u64().unwrap() as usize;
    let mut store = vec![0.0; storage_len(classes, dim)];
    let mut acc = NcAccumulator::new(classes, dim, &mut store).unwrap();
    let labels = c["labels"].as_array().unwrap();
    let feats = c["features"].as_array().unwrap();
    for (l, f) in labels.iter().zip(feats).rev() {
        let x: Vec<f64> = f
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        acc.push_f64(l.as_u64().unwrap() as usize, &x).unwrap();
    }
    let a = acc.metrics().unwrap();
    let b = run_case(c, false);
    assert!(((a.nc_loss - b.nc_loss) / b.nc_loss).abs() < 1e-12);
}
