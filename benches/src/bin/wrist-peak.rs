//! This core's physical limits, against which the kernels' figures are read: the single-thread
//! f32 FMA peak (independent multiply-add chains in registers, no memory) and the single-thread
//! read bandwidth from DRAM (a buffer far larger than the caches) and from the L2-sized and
//! L3-sized working sets.
//!
//! ```sh
//! cargo run --release -p wrist-benches --bin wrist-peak
//! ```
//!
//! x86_64 with AVX2+FMA: 256-bit FMAs (and AVX-512F ones where the CPU has them); elsewhere a
//! portable 16-lane loop (what the compiler makes of it).

use std::hint::black_box;
use std::time::Instant;

/// Best of `reps` timings of `f`, in seconds.
fn best(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut b = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        f();
        b = b.min(t.elapsed().as_secs_f64());
    }
    b
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use core::arch::x86_64::*;

    /// `n` iterations of 12 independent 8-lane FMA chains: 96·n multiply-adds.
    #[target_feature(enable = "avx2,fma")]
    pub fn fma_avx2(n: usize, seed: f32) -> f32 {
        let mut acc = [_mm256_set1_ps(seed); 12];
        let a = _mm256_set1_ps(0.999_999);
        let b = _mm256_set1_ps(1e-7);
        for _ in 0..n {
            for v in &mut acc {
                *v = _mm256_fmadd_ps(*v, a, b);
            }
        }
        let mut s = _mm256_setzero_ps();
        for v in acc {
            s = _mm256_add_ps(s, v);
        }
        let mut out = [0.0f32; 8];
        // SAFETY: `out` is 8 writable f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), s) };
        out.iter().sum()
    }

    /// `n` iterations of 24 independent 16-lane FMA chains: 384·n multiply-adds.
    #[target_feature(enable = "avx512f")]
    pub fn fma_avx512(n: usize, seed: f32) -> f32 {
        let mut acc = [_mm512_set1_ps(seed); 24];
        let a = _mm512_set1_ps(0.999_999);
        let b = _mm512_set1_ps(1e-7);
        for _ in 0..n {
            for v in &mut acc {
                *v = _mm512_fmadd_ps(*v, a, b);
            }
        }
        let mut s = _mm512_setzero_ps();
        for v in acc {
            s = _mm512_add_ps(s, v);
        }
        _mm512_reduce_add_ps(s)
    }

    /// Sums `x` with 256-bit loads (4 independent chains).
    #[target_feature(enable = "avx2")]
    pub fn read_avx2(x: &[f32]) -> f32 {
        let mut acc = [_mm256_setzero_ps(); 4];
        let chunks = x.chunks_exact(32);
        for c in chunks {
            for (k, v) in acc.iter_mut().enumerate() {
                // SAFETY: `c` has 32 elements, so 8·k + 8 ≤ 32 are readable.
                let l = unsafe { _mm256_loadu_ps(c.as_ptr().add(8 * k)) };
                *v = _mm256_add_ps(*v, l);
            }
        }
        let mut out = [0.0f32; 8];
        let s = _mm256_add_ps(_mm256_add_ps(acc[0], acc[1]), _mm256_add_ps(acc[2], acc[3]));
        // SAFETY: `out` is 8 writable f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), s) };
        out.iter().sum()
    }
}

/// `n` iterations of 8 independent 16-lane chains: 128·n multiply-adds.
fn fma_portable(n: usize, seed: f32) -> f32 {
    let mut acc = [[seed; 16]; 8];
    for _ in 0..n {
        for v in &mut acc {
            for l in v.iter_mut() {
                // a·b + c, as the runtime's portable kernels write it (`mul_add` would call
                // the software `fmaf` where the build has no FMA)
                *l = *l * 0.999_999 + 1e-7;
            }
        }
    }
    acc.iter().flatten().sum()
}

fn read_portable(x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 16];
    for c in x.chunks_exact(16) {
        for (a, v) in acc.iter_mut().zip(c) {
            *a += v;
        }
    }
    acc.iter().sum()
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split_once(':').map_or("", |x| x.1).trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

fn main() {
    println!("{} (1 thread)", cpu_model());
    let n = 20_000_000;
    #[cfg(target_arch = "x86_64")]
    let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
    #[cfg(not(target_arch = "x86_64"))]
    let avx2 = false;

    // FMA peak
    #[cfg(target_arch = "x86_64")]
    {
        if avx2 {
            // SAFETY: AVX2 and FMA were detected.
            let t = best(5, || {
                black_box(unsafe { x86::fma_avx2(n, black_box(1.0)) });
            });
            let g = 96.0 * n as f64 / t / 1e9;
            println!(
                "f32 FMA peak, AVX2 (256-bit): {g:.1} GMAC/s = {:.1} GFLOP/s",
                2.0 * g
            );
        }
        if is_x86_feature_detected!("avx512f") {
            // SAFETY: AVX-512F was detected.
            let t = best(5, || {
                black_box(unsafe { x86::fma_avx512(n / 2, black_box(1.0)) });
            });
            let g = 384.0 * (n / 2) as f64 / t / 1e9;
            println!(
                "f32 FMA peak, AVX-512 (512-bit): {g:.1} GMAC/s = {:.1} GFLOP/s",
                2.0 * g
            );
        } else {
            println!("f32 FMA peak, AVX-512: not on this CPU");
        }
    }
    let t = best(3, || {
        black_box(fma_portable(n / 4, black_box(1.0)));
    });
    let g = 128.0 * (n / 4) as f64 / t / 1e9;
    println!("f32 FMA, portable code: {g:.1} GMAC/s");

    // read bandwidth
    for (what, bytes, reps) in [
        ("L2-sized (256 KiB)", 256usize << 10, 2000usize),
        ("L3-sized (4 MiB)", 4 << 20, 200),
        ("DRAM (1 GiB)", 1 << 30, 3),
    ] {
        let x: Vec<f32> = (0..bytes / 4).map(|i| (i % 7) as f32).collect();
        let t = best(3, || {
            for _ in 0..reps {
                #[cfg(target_arch = "x86_64")]
                if avx2 {
                    // SAFETY: AVX2 was detected.
                    black_box(unsafe { x86::read_avx2(black_box(&x)) });
                    continue;
                }
                black_box(read_portable(black_box(&x)));
            }
        });
        println!(
            "read bandwidth, {what}: {:.1} GB/s",
            (bytes * reps) as f64 / t / 1e9
        );
    }
}
