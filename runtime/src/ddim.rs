//! The fixed-step DDIM sampler (eta = 0), as diffusers' `DDIMScheduler.step` computes it with
//! `use_clipped_model_output = False` and no thresholding. The scalars of every step are
//! precomputed at conversion ([`crate::blob::DdimStep`]); this file applies them.
#![forbid(unsafe_code)]

use crate::blob::DdimStep;
use crate::config::PredictionType;

/// One step: `sample` (x_t) becomes x_prev in place, given the model output.
///
/// - epsilon: x̂₀ = (x_t − √(1−ᾱ_t)·ε̂)/√ᾱ_t, ε = ε̂
/// - sample:  x̂₀ = model output, ε = (x_t − √ᾱ_t·x̂₀)/√(1−ᾱ_t) (from the unclipped x̂₀)
/// - v_prediction: x̂₀ = √ᾱ_t·x_t − √(1−ᾱ_t)·v̂, ε = √ᾱ_t·v̂ + √(1−ᾱ_t)·x_t
/// - then x̂₀ is clamped to ±clip (if set) and x_prev = √ᾱ_prev·x̂₀ + √(1−ᾱ_prev)·ε.
pub fn step(
    st: &DdimStep,
    pred: PredictionType,
    clip: Option<f32>,
    model_out: &[f32],
    sample: &mut [f32],
) {
    for (x, &m) in sample.iter_mut().zip(model_out) {
        let (x0, eps) = match pred {
            PredictionType::Epsilon => ((*x - st.sqrt_beta_prod * m) / st.sqrt_alpha_prod, m),
            PredictionType::Sample => (m, (*x - st.sqrt_alpha_prod * m) / st.sqrt_beta_prod),
            // each product rounded, then the sum: torch's separate float32 ops (no FMA)
            PredictionType::VPrediction => (
                st.sqrt_alpha_prod * *x - st.sqrt_beta_prod * m,
                st.sqrt_alpha_prod * m + st.sqrt_beta_prod * *x,
            ),
        };
        let x0 = match clip {
            // torch.clamp: NaN stays NaN
            Some(r) => {
                if x0 > r {
                    r
                } else if x0 < -r {
                    -r
                } else {
                    x0
                }
            }
            None => x0,
        };
        *x = st.sqrt_alpha_prod_prev * x0 + st.direction_coef * eps;
    }
}

#[cfg(test)]
#[allow(clippy::excessive_precision)] // values quoted from the spec's 10-step table
mod tests {
    use super::*;
    fn st() -> DdimStep {
        // t = 10 → prev 0 of the 10-step Push-T table (spec §4.4)
        DdimStep {
            timestep: 10,
            alpha_prod: 0.966_716_647,
            alpha_prod_prev: 0.999_368_727,
            sqrt_alpha_prod: 0.983_217_478,
            sqrt_beta_prod: 0.182_437_256,
            sqrt_alpha_prod_prev: 0.999_684_334,
            direction_coef: 0.025_125_142_2,
        }
    }
    #[test]
    fn epsilon_and_sample_agree_on_consistent_inputs() {
        // If the model predicts ε exactly, the sample-type prediction of the same x̂₀ gives the
        // same step.
        let s = st();
        let (x0, eps) = (0.3f32, -0.7f32);
        let xt = s.sqrt_alpha_prod * x0 + s.sqrt_beta_prod * eps;
        let mut a = [xt];
        step(&s, PredictionType::Epsilon, Some(1.0), &[eps], &mut a);
        let mut b = [xt];
        step(&s, PredictionType::Sample, Some(1.0), &[x0], &mut b);
        assert!((a[0] - b[0]).abs() < 1e-6);
        let want = s.sqrt_alpha_prod_prev * x0 + s.direction_coef * eps;
        assert!((a[0] - want).abs() < 1e-6);
    }
    #[test]
    fn v_prediction_agrees_with_epsilon_on_consistent_inputs() {
        // v = √ᾱ·ε − √(1−ᾱ)·x₀ for the x_t made from (x₀, ε): the step equals the ε step.
        let s = st();
        for (x0, eps) in [(0.3f32, -0.7f32), (-0.9, 0.2), (0.0, 1.5)] {
            let xt = s.sqrt_alpha_prod * x0 + s.sqrt_beta_prod * eps;
            let v = s.sqrt_alpha_prod * eps - s.sqrt_beta_prod * x0;
            let mut a = [xt];
            step(&s, PredictionType::Epsilon, Some(1.0), &[eps], &mut a);
            let mut b = [xt];
            step(&s, PredictionType::VPrediction, Some(1.0), &[v], &mut b);
            assert!(
                (a[0] - b[0]).abs() < 1e-6,
                "{x0} {eps}: {} vs {}",
                a[0],
                b[0]
            );
        }
    }
    #[test]
    fn v_prediction_formula_in_f32() {
        // x̂₀ = √ᾱ·x − √(1−ᾱ)·v and ε = √ᾱ·v + √(1−ᾱ)·x, each product rounded to f32
        let s = DdimStep {
            sqrt_alpha_prod_prev: 1.0,
            direction_coef: 0.0,
            ..st()
        };
        let (x, v) = (0.625f32, -0.375f32);
        let mut a = [x];
        step(&s, PredictionType::VPrediction, None, &[v], &mut a);
        let x0 = s.sqrt_alpha_prod * x - s.sqrt_beta_prod * v;
        assert_eq!(a[0].to_bits(), x0.to_bits());
        let s = DdimStep {
            sqrt_alpha_prod_prev: 0.0,
            direction_coef: 1.0,
            ..st()
        };
        let mut b = [x];
        step(&s, PredictionType::VPrediction, None, &[v], &mut b);
        let eps = s.sqrt_alpha_prod * v + s.sqrt_beta_prod * x;
        assert_eq!(b[0].to_bits(), eps.to_bits());
        // the clip applies to x̂₀; ε keeps the unclipped values
        let s = DdimStep {
            sqrt_alpha_prod_prev: 1.0,
            direction_coef: 0.0,
            ..st()
        };
        let mut c = [4.0f32];
        step(&s, PredictionType::VPrediction, Some(1.0), &[-4.0], &mut c);
        assert_eq!(c[0], 1.0);
    }
    #[test]
    fn clip_applies_to_x0_only() {
        let s = DdimStep {
            sqrt_alpha_prod_prev: 1.0,
            direction_coef: 0.0,
            ..st()
        };
        let mut a = [5.0f32];
        step(&s, PredictionType::Sample, Some(1.0), &[3.0], &mut a);
        assert_eq!(a[0], 1.0);
        let mut b = [5.0f32];
        step(&s, PredictionType::Sample, None, &[3.0], &mut b);
        assert_eq!(b[0], 3.0);
    }
}
