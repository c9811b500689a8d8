//! The DDIM schedule, computed at conversion with the same float behaviour as diffusers
//! (0.38–0.43) builds and steps `DDIMScheduler` for LeRobot: the betas of the config's
//! `beta_schedule` (below), `alphas_cumprod` as torch's CPU cumprod (f64 running product, each
//! prefix rounded to f32), "leading" timestep spacing with steps_offset 0, `set_alpha_to_one`,
//! eta 0, and every per-step scalar a float32 operation on 0-d float32 tensors.
//!
//! Betas, as diffusers builds them on the CPU:
//! - `squaredcos_cap_v2`: the capped cosine schedule in f64, rounded to f32
//!   ([`betas_squaredcos_cap_v2`]);
//! - `linear`: `torch.linspace(beta_start, beta_end, N, dtype=float32)` ([`linspace_f32`]);
//! - `scaled_linear`: `torch.linspace(beta_start**0.5, beta_end**0.5, N, dtype=float32) ** 2`.
//!
//! diffusers' `sigmoid` (DDPMScheduler only; DDIMScheduler, which wrist's sampler is, refuses
//! it) and any other name are refused with the setting named.

use wrist_runtime::blob::{DdimSchedule, DdimStep};
use wrist_runtime::config::MAX_DDIM_STEPS;

/// A `beta_schedule` wrist can compute bit for bit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BetaSchedule {
    /// `squaredcos_cap_v2` (beta_start and beta_end play no part).
    SquaredcosCapV2,
    /// `linear` from beta_start to beta_end.
    Linear {
        /// beta_start.
        start: f64,
        /// beta_end.
        end: f64,
    },
    /// `scaled_linear`: linear in √β from √beta_start to √beta_end, squared.
    ScaledLinear {
        /// beta_start.
        start: f64,
        /// beta_end.
        end: f64,
    },
}

impl BetaSchedule {
    /// The schedule a config's `beta_schedule`, `beta_start` and `beta_end` name; `Err` carries
    /// the setting at fault and why it cannot run.
    pub fn from_config(name: &str, start: f64, end: f64) -> Result<Self, (&'static str, String)> {
        match name {
            "squaredcos_cap_v2" => Ok(Self::SquaredcosCapV2),
            "linear" | "scaled_linear" => {
                // in (0, 1), also once rounded to f32, so that every ᾱ is in (0, 1]
                let check = |field: &'static str, x: f64| {
                    if x > 0.0 && x < 1.0 && (x as f32) < 1.0 {
                        Ok(())
                    } else {
                        Err((field, format!("{x} must lie in (0, 1) for {name} betas")))
                    }
                };
                check("beta_start", start)?;
                check("beta_end", end)?;
                Ok(if name == "linear" {
                    Self::Linear { start, end }
                } else {
                    Self::ScaledLinear { start, end }
                })
            }
            "sigmoid" => Err((
                "beta_schedule",
                "sigmoid betas are not implemented (diffusers' DDIMScheduler, the sampler \
                 wrist runs, does not offer them either); linear, scaled_linear or \
                 squaredcos_cap_v2"
                    .into(),
            )),
            _ => Err((
                "beta_schedule",
                "not a schedule diffusers' DDIMScheduler offers; linear, scaled_linear or \
                 squaredcos_cap_v2"
                    .into(),
            )),
        }
    }

    /// The `n` train-time betas.
    pub fn betas(&self, n: usize) -> Vec<f32> {
        match *self {
            Self::SquaredcosCapV2 => betas_squaredcos_cap_v2(n),
            Self::Linear { start, end } => linspace_f32(start as f32, end as f32, n),
            Self::ScaledLinear { start, end } => {
                linspace_f32(start.sqrt() as f32, end.sqrt() as f32, n)
                    .into_iter()
                    .map(|b| b * b)
                    .collect()
            }
        }
    }
}

/// `torch.linspace(start, end, n, dtype=torch.float32)` as torch's CPU kernel fills it:
/// step = (end − start)/(n − 1) in f32; the first ⌊n/2⌋ entries are start + step·i and the
/// rest end − step·(n − 1 − i) (so the last entry is exactly `end`), each one fused
/// multiply-add. That is what torch's CPU builds for AVX2 and AVX-512 compute (the compiler
/// contracts the kernel's `start + step * i` there); forcing `ATEN_CPU_CAPABILITY=default`
/// rounds the product separately and changes some entries by an ulp.
pub fn linspace_f32(start: f32, end: f32, n: usize) -> Vec<f32> {
    match n {
        0 => return Vec::new(),
        1 => return vec![start],
        _ => {}
    }
    let step = (end - start) / (n - 1) as f32;
    let half = n / 2;
    (0..n)
        .map(|i| {
            if i < half {
                step.mul_add(i as f32, start)
            } else {
                (-step).mul_add((n - 1 - i) as f32, end)
            }
        })
        .collect()
}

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

/// The fixed DDIM table for `n` steps over `betas.len()` train timesteps.
pub fn ddim_schedule(betas: &[f32], n: usize) -> Result<DdimSchedule, String> {
    let num_train = betas.len();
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
    let ac = alphas_cumprod(betas);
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
        let s = ddim_schedule(&betas_squaredcos_cap_v2(100), 10).unwrap();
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
        let b = betas_squaredcos_cap_v2(100);
        assert!(ddim_schedule(&b, 0).is_err() && ddim_schedule(&b, 101).is_err());
    }

    // Produced by torch 2.11.0 / diffusers 0.39.0 on the CPU (AVX-512 build; the AVX2 build
    // gives the same bits): DDIMScheduler(num_train_timesteps=100, beta_start=1e-4,
    // beta_end=0.02, beta_schedule=...).betas, and alphas_cumprod at set_timesteps(10).
    const TORCH_LINEAR_BETAS: [u32; 100] = [
        0x38d1_b717,
        0x399d_d0e4,
        0x3a03_9a01,
        0x3a38_4b91,
        0x3a6c_fd20,
        0x3a90_d758,
        0x3aab_301f,
        0x3ac5_88e7,
        0x3adf_e1ae,
        0x3afa_3a76,
        0x3b0a_499f,
        0x3b17_7603,
        0x3b24_a266,
        0x3b31_ceca,
        0x3b3e_fb2e,
        0x3b4c_2792,
        0x3b59_53f6,
        0x3b66_805a,
        0x3b73_acbd,
        0x3b80_6c91,
        0x3b87_02c2,
        0x3b8d_98f4,
        0x3b94_2f26,
        0x3b9a_c558,
        0x3ba1_5b8a,
        0x3ba7_f1bc,
        0x3bae_87ee,
        0x3bb5_1e20,
        0x3bbb_b452,
        0x3bc2_4a84,
        0x3bc8_e0b6,
        0x3bcf_76e7,
        0x3bd6_0d19,
        0x3bdc_a34b,
        0x3be3_397d,
        0x3be9_cfaf,
        0x3bf0_65e1,
        0x3bf6_fc13,
        0x3bfd_9245,
        0x3c02_143b,
        0x3c05_5f54,
        0x3c08_aa6d,
        0x3c0b_f586,
        0x3c0f_409f,
        0x3c12_8bb8,
        0x3c15_d6d1,
        0x3c19_21ea,
        0x3c1c_6d03,
        0x3c1f_b81c,
        0x3c23_0335,
        0x3c26_4e4d,
        0x3c29_9966,
        0x3c2c_e47f,
        0x3c30_2f98,
        0x3c33_7ab1,
        0x3c36_c5ca,
        0x3c3a_10e3,
        0x3c3d_5bfc,
        0x3c40_a715,
        0x3c43_f22e,
        0x3c47_3d47,
        0x3c4a_8860,
        0x3c4d_d379,
        0x3c51_1e92,
        0x3c54_69ab,
        0x3c57_b4c4,
        0x3c5a_ffdd,
        0x3c5e_4af6,
        0x3c61_960e,
        0x3c64_e127,
        0x3c68_2c40,
        0x3c6b_7759,
        0x3c6e_c272,
        0x3c72_0d8b,
        0x3c75_58a4,
        0x3c78_a3bd,
        0x3c7b_eed6,
        0x3c7f_39ef,
        0x3c81_4284,
        0x3c82_e810,
        0x3c84_8d9d,
        0x3c86_3329,
        0x3c87_d8b6,
        0x3c89_7e42,
        0x3c8b_23cf,
        0x3c8c_c95b,
        0x3c8e_6ee8,
        0x3c90_1474,
        0x3c91_ba01,
        0x3c93_5f8d,
        0x3c95_051a,
        0x3c96_aaa6,
        0x3c98_5033,
        0x3c99_f5bf,
        0x3c9b_9b4c,
        0x3c9d_40d8,
        0x3c9e_e665,
        0x3ca0_8bf1,
        0x3ca2_317e,
        0x3ca3_d70a,
    ];
    const TORCH_LINEAR_AC10: [u32; 10] = [
        0x3edd_9ee5,
        0x3f03_eb90,
        0x3f19_dffb,
        0x3f2f_dc4c,
        0x3f44_f046,
        0x3f58_1bec,
        0x3f68_6338,
        0x3f74_e372,
        0x3f7c_e79d,
        0x3f7f_f972,
    ];
    const TORCH_SCALED_BETAS: [u32; 100] = [
        0x38d1_b717,
        0x3906_8b7d,
        0x3927_ed85,
        0x394d_01a4,
        0x3975_c7d9,
        0x3991_2012,
        0x39a9_3543,
        0x39c3_237f,
        0x39de_eac4,
        0x39fc_8b17,
        0x3a0e_023a,
        0x3a1e_ab6f,
        0x3a30_4129,
        0x3a42_c369,
        0x3a56_322e,
        0x3a6a_8d79,
        0x3a7f_d54a,
        0x3a8b_04d0,
        0x3a96_953e,
        0x3aa2_9bef,
        0x3aaf_18e2,
        0x3abc_0c19,
        0x3ac9_7592,
        0x3ad7_554e,
        0x3ae5_ab4d,
        0x3af4_778e,
        0x3b01_dd09,
        0x3b09_b96d,
        0x3b11_d0f2,
        0x3b1a_2398,
        0x3b22_b160,
        0x3b2b_7a49,
        0x3b34_7e54,
        0x3b3d_bd7e,
        0x3b47_37cc,
        0x3b50_ed3b,
        0x3b5a_ddcb,
        0x3b65_097c,
        0x3b6f_7050,
        0x3b7a_1244,
        0x3b82_77ae,
        0x3b88_03c9,
        0x3b8d_ad76,
        0x3b93_74b2,
        0x3b99_5981,
        0x3b9f_5bde,
        0x3ba5_7bce,
        0x3bab_b94d,
        0x3bb2_145c,
        0x3bb8_8cff,
        0x3bbf_2332,
        0x3bc5_d6f6,
        0x3bcc_a848,
        0x3bd3_972d,
        0x3bda_a3a1,
        0x3be1_cda8,
        0x3be9_153d,
        0x3bf0_7a65,
        0x3bf7_fd1b,
        0x3bff_9d65,
        0x3c03_ad9e,
        0x3c07_9b54,
        0x3c0b_97d0,
        0x3c0f_a317,
        0x3c13_bd24,
        0x3c17_e5fb,
        0x3c1c_1d99,
        0x3c20_63ff,
        0x3c24_b92f,
        0x3c29_1d26,
        0x3c2d_8fe6,
        0x3c32_116e,
        0x3c36_a1c0,
        0x3c3b_40d8,
        0x3c3f_eeba,
        0x3c44_ab63,
        0x3c49_76d6,
        0x3c4e_510f,
        0x3c53_3a13,
        0x3c58_31dd,
        0x3c5d_3872,
        0x3c62_4dcd,
        0x3c67_71f2,
        0x3c6c_a4de,
        0x3c71_e693,
        0x3c77_3710,
        0x3c7c_9656,
        0x3c81_0232,
        0x3c83_c09c,
        0x3c86_866d,
        0x3c89_53a0,
        0x3c8c_2837,
        0x3c8f_0433,
        0x3c91_e794,
        0x3c94_d258,
        0x3c97_c480,
        0x3c9a_be0c,
        0x3c9d_befe,
        0x3ca0_c753,
        0x3ca3_d70b,
    ];
    const TORCH_SCALED_AC10: [u32; 10] = [
        0x3f12_cf4d,
        0x3f2b_3a05,
        0x3f41_850a,
        0x3f54_b7cf,
        0x3f64_3c4c,
        0x3f6f_e5c0,
        0x3f77_e7a8,
        0x3f7c_c279,
        0x3f7f_2c0e,
        0x3f7f_f972,
    ];
    const SD_SUM: u64 = 998_752_110_865;
    const SD_PICKS: [u32; 8] = [
        0x3a5e_d288,
        0x3a60_0dda,
        0x3b1f_1b12,
        0x3b9d_6922,
        0x3b9d_c6c2,
        0x3b9e_247f,
        0x3c44_51b9,
        0x3c44_9ba5,
    ];
    const SD_AC999: u32 = 0x3b98_b3b6;

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn linear_and_scaled_linear_betas_match_torch() {
        let lin = BetaSchedule::from_config("linear", 1e-4, 0.02).unwrap();
        assert_eq!(bits(&lin.betas(100)), TORCH_LINEAR_BETAS);
        let sl = BetaSchedule::from_config("scaled_linear", 1e-4, 0.02).unwrap();
        assert_eq!(bits(&sl.betas(100)), TORCH_SCALED_BETAS);
        for (b, want) in [(lin, TORCH_LINEAR_AC10), (sl, TORCH_SCALED_AC10)] {
            let s = ddim_schedule(&b.betas(100), 10).unwrap();
            let got: Vec<u32> = s.steps.iter().map(|st| st.alpha_prod.to_bits()).collect();
            assert_eq!(got, want);
        }
    }

    #[test]
    fn scaled_linear_1000_matches_torch() {
        // DDIMScheduler(num_train_timesteps=1000, beta_start=0.00085, beta_end=0.012,
        // beta_schedule="scaled_linear") on torch 2.11.0: sum of the bit patterns, a few
        // entries (either side of the halfway switch) and alphas_cumprod[999]
        let b = BetaSchedule::from_config("scaled_linear", 0.00085, 0.012)
            .unwrap()
            .betas(1000);
        let sum: u64 = b.iter().map(|x| x.to_bits() as u64).sum();
        assert_eq!(sum, SD_SUM);
        let picks = [0, 1, 250, 499, 500, 501, 998, 999].map(|i| b[i].to_bits());
        assert_eq!(picks, SD_PICKS);
        assert_eq!(alphas_cumprod(&b)[999].to_bits(), SD_AC999);
    }

    #[test]
    fn linspace_edges() {
        assert_eq!(linspace_f32(0.5, 2.0, 1), vec![0.5]);
        assert!(linspace_f32(0.5, 2.0, 0).is_empty());
        let l = linspace_f32(1e-4, 0.02, 7);
        assert_eq!((l[0], l[6]), (1e-4, 0.02));
    }

    #[test]
    fn schedules_refused_or_checked_by_name() {
        for bad in ["sigmoid", "cosine", ""] {
            let (f, why) = BetaSchedule::from_config(bad, 1e-4, 0.02).unwrap_err();
            assert_eq!(f, "beta_schedule", "{why}");
        }
        assert_eq!(
            BetaSchedule::from_config("linear", 0.0, 0.02)
                .unwrap_err()
                .0,
            "beta_start"
        );
        assert_eq!(
            BetaSchedule::from_config("scaled_linear", 1e-4, 1.0)
                .unwrap_err()
                .0,
            "beta_end"
        );
        assert_eq!(
            BetaSchedule::from_config("squaredcos_cap_v2", 0.0, 5.0),
            Ok(BetaSchedule::SquaredcosCapV2)
        );
    }
}
