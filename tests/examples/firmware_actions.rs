//! `cargo run --release -p wrist-tests --example firmware_actions -- <blob>`: the actions the
//! firmware images (firmware-sim/image on x86, firmware-sim/cortex-m on a Cortex-M7 under QEMU)
//! must print for `<blob>`, computed by the host runtime on the portable kernel path, one
//! `action <s> <bits>...` line per step (`wrist_tests::firmware_actions`). tests/arm/cortex-m.sh
//! compares the Cortex-M image's output with these lines.
fn main() {
    let path = std::env::args()
        .nth(1)
        .expect("usage: firmware_actions <blob>");
    let blob = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    for line in wrist_tests::firmware_actions(&blob) {
        println!("{line}");
    }
}
