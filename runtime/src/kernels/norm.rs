//! GroupNorm.

/// Σ f(v) over `x` in f64, 8 partial sums.
#[inline(always)]
fn sum_f64(x: &[f32], f: impl Fn(f64) -> f64) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut it = x.chunks_exact(8);
    for c in &mut it {
        for (a, v) in acc.iter_mut().zip(c) {
            *a += f(*v as f64);
        }
    }
    for (a, v) in acc.iter_mut().zip(it.remainder()) {
        *a += f(*v as f64);
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))
}

/// [`group_norm`](super::dispatch::group_norm), portable code (the arch paths compile this with their features).
#[inline(always)]
pub fn group_norm_portable(
    x: &mut [f32],
    channels: usize,
    groups: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
) {
    let l = x.len() / channels;
    let cpg = channels / groups;
    debug_assert_eq!(x.len(), channels * l);
    debug_assert_eq!(channels % groups, 0);
    for g in 0..groups {
        let block = &mut x[g * cpg * l..(g + 1) * cpg * l];
        let n = block.len() as f64;
        let mean = sum_f64(block, |v| v) / n;
        let var = sum_f64(block, |v| (v - mean) * (v - mean)) / n;
        let rstd = (1.0 / libm::sqrt(var + eps as f64)) as f32;
        let mean = mean as f32;
        for (ci, row) in block.chunks_exact_mut(l).enumerate() {
            let c = g * cpg + ci;
            let (ga, be) = (gamma[c], beta[c]);
            for v in row {
                *v = (*v - mean) * rstd * ga + be;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::kernels::dispatch::group_norm;
    #[test]
    fn normalises_each_group() {
        let mut x = [1.0, 2.0, 3.0, 4.0, 10.0, 10.0, 20.0, 20.0];
        group_norm(&mut x, 4, 2, &[1.0; 4], &[0.0, 0.0, 1.0, 1.0], 0.0);
        let s = (1.25f32).sqrt();
        let want = [
            -1.5 / s,
            -0.5 / s,
            0.5 / s,
            1.5 / s,
            -1.0 + 1.0,
            -1.0 + 1.0,
            2.0,
            2.0,
        ];
        for (a, b) in x.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{x:?}");
        }
    }
}
