//! The DDIM schedule, computed at conversion with the same float behaviour as diffusers
//! (0.38–0.43) builds and steps `DDIMScheduler` for LeRobot: `squaredcos_cap_v2` betas in f64
//! rounded to f32, `alphas_cumprod` as torch's CPU cumprod (f64 running product, each prefix
//! rounded to f32), "leading" timestep spacing with steps_offset 0, `set_alpha_to_one`, eta 0,
//! and every per-step scalar a float32 operation on 0-d float32 tensors.

use wrist_runtime::blob::{DdimSchedule, DdimStep};
use wrist_runtime::config::MAX_DDIM_STEPS;

/// β_i = min(1 − ᾱ((i+1)/N)/ᾱ(i/N), 0.999) with ᾱ(τ) = cos²((τ + 0.008)/1.008 · π/2), in f64,
/// stored as f32.
pub fn betas_squaredcos_cap_v2(n: usize) -> Vec<f32> {
    let abar = |t: f64| {
        ((t + 0.008) / 1.008 * std::f64::consts::PI / 2.0)
            .cos()
            .powi(2)
    };
    (0..n)
        .map(|i| {
            let t1 = i as f64 / n as f64;
            let t2 = (i + 1) as f64 / n as f64;
            (1.0 - abar(t2) / abar(t1)).min(0.999) as f32
        })
        .collect()
}

/// ᾱ = cumprod(1 − β) as torch computes it on CPU float32.
pub fn alphas_cumprod(betas: &[f32]) -> Vec<f32> {
    let mut acc = 1.0f64;
    betas
        .iter()
        .map(|&b| {
            acc *= (1.0f32 - b) as f64;
            acc as f32
        })
        .collect()
}

/// `set_timesteps(n)` with "leading" spacing: reversed(arange(n) · (N // n)).
pub fn leading_timesteps(num_train: usize, n: usize) -> Vec<usize> {
    let ratio = num_train / n;
    (0..n).rev().map(|i| i * ratio).collect()
}

/// The fixed DDIM table for `n` steps.
pub fn ddim_schedule(num_train: usize, n: usize) -> Result<DdimSchedule, String> {
    if n == 0 || n > num_train {
        return Err(format!(
            "--ddim-steps {n} must be in 1..={num_train} (num_train_timesteps)"
        ));
    }
    if n > MAX_DDIM_STEPS {
        return Err(format!(
            "--ddim-steps {n}: at most {MAX_DDIM_STEPS} steps fit in a blob"
        ));
    }
    let ac = alphas_cumprod(&betas_squaredcos_cap_v2(num_train));
    let ratio = num_train / n;
    let mut steps = heapless::Vec::new();
    for t in leading_timesteps(num_train, n) {
        let a_t = ac[t];
        let a_prev = if t >= ratio { ac[t - ratio] } else { 1.0f32 };
        let beta_t = 1.0f32 - a_t;
        let st = DdimStep {
            timestep: t as u32,
            alpha_prod: a_t,
            alpha_prod_prev: a_prev,
            sqrt_alpha_prod: a_t.sqrt(),
            sqrt_beta_prod: beta_t.sqrt(),
            sqrt_alpha_prod_prev: a_prev.sqrt(),
            // (1 − ᾱ_prev − σ²)^0.5 with σ = eta·… = 0
            direction_coef: ((1.0f32 - a_prev) - 0.0f32).sqrt(),
        };
        steps.push(st).map_err(|_| "too many steps".to_string())?;
    }
    Ok(DdimSchedule {
        num_train_timesteps: num_train as u32,
        steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    // Values from the spec (shared/spec/lerobot-diffusion.md §4.1–4.4), measured on diffusers.
    #[test]
    fn betas_and_alphas_match_diffusers() {
        let b = betas_squaredcos_cap_v2(100);
        assert_eq!(b[0].to_bits(), 0x3a25_7c97);
        assert_eq!(b[99], 0.999);
        let ac = alphas_cumprod(&b);
        assert_eq!(ac[0].to_bits(), 0x3f7f_d6a1);
        assert_eq!(ac[90].to_bits(), 0x3ca0_1b86);
        assert_eq!(ac[99].to_bits(), 0x3482_619c);
    }

    #[test]
    fn timesteps_leading() {
        assert_eq!(
            leading_timesteps(100, 10),
            vec![90, 80, 70, 60, 50, 40, 30, 20, 10, 0]
        );
        assert_eq!(
            leading_timesteps(100, 8),
            vec![84, 72, 60, 48, 36, 24, 12, 0]
        );
        assert_eq!(leading_timesteps(100, 30)[..3], [87, 84, 81]);
    }

    #[test]
    fn ten_step_table() {
        let s = ddim_schedule(100, 10).unwrap();
        let first = s.steps[0];
        assert_eq!(first.timestep, 90);
        assert_eq!(first.alpha_prod.to_bits(), 0x3ca0_1b86);
        assert!((first.sqrt_beta_prod as f64 - 0.990_179_598f64).abs() < 1e-9);
        assert!((first.sqrt_alpha_prod as f64 - 0.139_801_189f64).abs() < 1e-9);
        assert!((first.sqrt_alpha_prod_prev as f64 - 0.291_798_204f64).abs() < 1e-9);
        let last = s.steps[9];
        assert_eq!(
            (last.timestep, last.alpha_prod_prev, last.direction_coef),
            (0, 1.0, 0.0)
        );
        assert!(ddim_schedule(100, 0).is_err() && ddim_schedule(100, 101).is_err());
    }
}
