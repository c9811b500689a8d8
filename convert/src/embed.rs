//! The diffusion-step embedding, folded at conversion: for each fixed DDIM timestep t,
//! `diffusion_step_encoder(t)` = Linear(4E→E)(Mish(Linear(E→4E)(sinusoidal(t)))).

use wrist_runtime::kernels::{linear, mish_inplace};
use wrist_runtime::weights::{pack, packed_len, Weights};

/// `DiffusionSinusoidalPosEmb(dim)(t)` in float32 as torch computes it: c = ln(10000)/(half−1)
/// in f64, freq_i = exp(f32(i)·f32(−c)) in f32, arg = f32(t)·freq_i, [sin(arg…), cos(arg…)].
pub fn sinusoidal(dim: usize, t: usize) -> Vec<f32> {
    let half = dim / 2;
    let c = (10000f64.ln() / (half as f64 - 1.0)) as f32;
    let mut out = vec![0.0f32; dim];
    for i in 0..half {
        let freq = libm_expf(i as f32 * -c);
        let arg = t as f32 * freq;
        out[i] = arg.sin();
        out[half + i] = arg.cos();
    }
    out
}

fn libm_expf(x: f32) -> f32 {
    x.exp()
}

/// The step-encoder MLP applied to each timestep: rows of E values.
pub fn step_embedding_table(
    timesteps: &[usize],
    dim: usize,
    w1: &[f32],
    b1: &[f32],
    w2: &[f32],
    b2: &[f32],
) -> Vec<f32> {
    let mut out = Vec::with_capacity(timesteps.len() * dim);
    let mut hidden = vec![0.0f32; 4 * dim];
    let mut y = vec![0.0f32; dim];
    // the runtime's linear reads weights packed in panels of output channels
    let packed = |w: &[f32], shape: [usize; 2]| {
        let mut p = vec![0.0f32; packed_len(&shape, 0)];
        assert!(pack(w, &shape, 0, 0.0, &mut p), "step encoder weight shape");
        p
    };
    let (w1, w2) = (packed(w1, [4 * dim, dim]), packed(w2, [dim, 4 * dim]));
    for &t in timesteps {
        let e = sinusoidal(dim, t);
        linear(&e, &Weights::F32(&w1), Some(b1), &mut hidden);
        mish_inplace(&mut hidden);
        linear(&hidden, &Weights::F32(&w2), Some(b2), &mut y);
        out.extend_from_slice(&y);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn sinusoidal_layout() {
        let e = sinusoidal(128, 0);
        assert!(e[..64].iter().all(|&v| v == 0.0));
        assert!(e[64..].iter().all(|&v| v == 1.0));
        let e = sinusoidal(128, 90);
        // freq_0 = 1: sin(90), cos(90)
        assert_eq!(e[0], 90f32.sin());
        assert_eq!(e[64], 90f32.cos());
    }
}
