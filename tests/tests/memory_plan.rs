//! The liveness-based memory plan on every golden configuration: no two tensors alive at the same
//! op share bytes, every tensor fits the work region, the plan is at least the lower bound, and
//! the Push-T size (the pusht-full case) fits 1 MiB within 10 % of the bound.

use std::path::Path;
use wrist_runtime::arena::{model_graph, plan};
use wrist_runtime::planner::conflict;

#[test]
fn golden_configs_plan_without_overlap() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/policy");
    let mut cases: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    cases.sort();
    let mut n = 0;
    for case in cases {
        let cfg_path = case.join("pretrained_model/config.json");
        let Ok(text) = std::fs::read_to_string(&cfg_path) else {
            continue;
        };
        let cfg = wrist_convert::lerobot::parse_config(&text).unwrap().model;
        let mg = model_graph(&cfg);
        let p = plan(&cfg);
        assert_eq!(conflict(&mg.graph, &p.placement()), None, "{case:?}");
        for (i, t) in mg.graph.tensors().iter().enumerate() {
            assert!(p.spans[i].0 + t.size <= p.work_len, "{case:?} tensor {i}");
        }
        assert!(p.total_bytes >= p.lower_bound_bytes);
        let ratio = p.total_bytes as f64 / p.lower_bound_bytes as f64;
        let name = case.file_name().unwrap().to_string_lossy().to_string();
        println!(
            "{name:<16} planned {:>9} B  lower bound {:>9} B  ratio {ratio:.4}  peak at {}",
            p.total_bytes,
            p.lower_bound_bytes,
            mg.graph.ops()[p.peak_op]
        );
        if name == "pusht-full" {
            assert!(p.total_bytes <= 1 << 20, "{}", p.total_bytes);
            assert!(ratio <= 1.10, "{ratio}");
        }
        n += 1;
    }
    assert!(n >= 9, "found {n} golden configs");
}
