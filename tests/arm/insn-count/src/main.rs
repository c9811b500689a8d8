//! The instruction-count program of `tests/arm/count.sh`: runs as `/init` of a tiny initramfs
//! on aarch64 Linux under `qemu-system-aarch64` with the `insn_count` TCG plugin, and for each
//! blob named on the kernel command line and each kernel path (portable, NEON) runs one encoder
//! pass, one UNet step and one whole chunk (`predict_chunk`: n_obs_steps encoder passes and the
//! DDIM loop) on fixed inputs, each between two markers. A marker is `hint #0x55` (a NOP on
//! hardware), which the plugin turns into a line `wrist-mark N COUNT` in its log; this program
//! prints, in the same order, which measurement each marker pair delimits. Then it powers the
//! machine off.
//!
//! Fixed inputs: frame byte i = (i·31 + 17) mod 251, state[j] = 100 + j, noise k = sin(0.37·k)
//! (those of the firmware images at step 1).

use std::io::Write;
use wrist_runtime::kernels::{set_path, Path};
use wrist_runtime::{Observation, Policy};

/// Marks a point for the plugin (see the module docs).
#[inline(always)]
fn mark() {
    #[cfg(target_arch = "aarch64")]
    // SAFETY: `hint #0x55` is an unallocated hint: it executes as a NOP and touches nothing.
    unsafe {
        core::arch::asm!("hint #0x55", options(nomem, nostack, preserves_flags))
    };
}

/// 64-byte aligned copy of a file.
fn read_aligned(path: &str) -> std::io::Result<(Vec<u64>, usize)> {
    let bytes = std::fs::read(path)?;
    let mut v = vec![0u64; bytes.len().div_ceil(8) + 8];
    // align to 64 bytes within the u64 buffer
    let off = (v.as_ptr() as *const u8).align_offset(64);
    let base = v.as_mut_ptr() as *mut u8;
    // SAFETY: `v` holds bytes.len() + 64 bytes; the copy starts `off` ≤ 63 bytes in.
    unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), base.add(off), bytes.len()) };
    Ok((v, off))
}

fn measure(name: &str, blob: &[u8], path: Path, out: &mut impl Write) -> Result<(), String> {
    let need = Policy::arena_bytes(blob).map_err(|e| e.to_string())?;
    let mut arena_words = vec![0u64; need.div_ceil(8) + 8];
    let off = (arena_words.as_ptr() as *const u8).align_offset(64);
    let arena = {
        let p = arena_words.as_mut_ptr() as *mut u8;
        // SAFETY: the buffer holds need + 64 bytes; the slice starts off ≤ 63 bytes in.
        unsafe { std::slice::from_raw_parts_mut(p.add(off), need) }
    };
    if !set_path(path) {
        return Err(format!("no {path:?} path here"));
    }
    let mut p = Policy::new(blob, arena).map_err(|e| e.to_string())?;
    let cfg = p.config().clone();
    let frame: Vec<u8> = (0..cfg.image.frame_bytes())
        .map(|i| ((i * 31 + 17) % 251) as u8)
        .collect();
    let state: Vec<f32> = (0..cfg.state_dim as usize)
        .map(|j| 100.0 + j as f32)
        .collect();
    let noise: Vec<f32> = (0..cfg.chunk_len())
        .map(|k| libm::sinf(0.37 * k as f32))
        .collect();
    let mut feat = vec![0.0f32; cfg.feature_dim()];
    let mut chunk = vec![0.0f32; cfg.chunk_len()];
    let mut step_out = vec![0.0f32; cfg.chunk_len()];
    let frames = [frame.as_slice()];
    let window: Vec<Observation<'_>> = (0..cfg.n_obs_steps)
        .map(|_| Observation {
            images: &frames,
            state: &state,
            env_state: &[],
        })
        .collect();
    let e = |e: wrist_runtime::Error| e.to_string();
    // The chunk first (it also sets the global_cond the UNet step uses).
    writeln!(out, "count {name} {path:?} chunk").ok();
    out.flush().ok();
    mark();
    p.predict_chunk(&window, &noise, &mut chunk).map_err(e)?;
    mark();
    writeln!(out, "count {name} {path:?} encoder").ok();
    out.flush().ok();
    mark();
    p.encode_frame(&frame, &mut feat).map_err(e)?;
    mark();
    writeln!(out, "count {name} {path:?} unet_step").ok();
    out.flush().ok();
    mark();
    p.unet_step(0, &noise, &mut step_out).map_err(e)?;
    mark();
    let bits: u64 = chunk.iter().fold(0xcbf29ce484222325u64, |h, v| {
        (h ^ v.to_bits() as u64).wrapping_mul(0x100000001b3)
    });
    writeln!(
        out,
        "result {name} {path:?} ddim_steps {} n_obs_steps {} chunk_fnv {bits:016x} chunk[0] {}",
        p.header().schedule.steps.len(),
        cfg.n_obs_steps,
        chunk[0]
    )
    .ok();
    Ok(())
}

fn power_off() -> ! {
    #[cfg(target_arch = "aarch64")]
    // SAFETY: reboot(2) with LINUX_REBOOT_CMD_POWER_OFF; as PID 1 it stops the machine and does
    // not return on success.
    unsafe {
        core::arch::asm!("svc #0", in("x8") 142u64, in("x0") 0xfee1_deadu64, in("x1") 672274793u64,
                         in("x2") 0x4321_fedcu64, options(nostack));
    }
    std::process::exit(0)
}

fn main() {
    let mut out = std::io::stdout();
    // blobs: /blobs/*.blob, in name order
    let mut names: Vec<String> = std::fs::read_dir("/blobs")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path().display().to_string())
                .filter(|p| p.ends_with(".blob"))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    if names.is_empty() {
        writeln!(out, "count error: no /blobs/*.blob").ok();
    }
    for path in &names {
        let (words, off) = match read_aligned(path) {
            Ok(b) => b,
            Err(e) => {
                writeln!(out, "count error: {path}: {e}").ok();
                continue;
            }
        };
        let len = std::fs::metadata(path)
            .map(|m| m.len() as usize)
            .unwrap_or(0);
        // SAFETY: `words` holds the file's bytes starting `off` bytes in.
        let blob =
            unsafe { std::slice::from_raw_parts((words.as_ptr() as *const u8).add(off), len) };
        let name = std::path::Path::new(path)
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        for kp in [Path::Portable, Path::Neon] {
            if let Err(msg) = measure(&name, blob, kp, &mut out) {
                writeln!(out, "count error: {name} {kp:?}: {msg}").ok();
            }
        }
    }
    writeln!(out, "count done").ok();
    out.flush().ok();
    power_off()
}
