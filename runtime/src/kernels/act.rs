//! Element-wise activations.

/// Mish(x) = x · tanh(softplus(x)) = x · tanh(ln(1 + eˣ)), evaluated as PyTorch does it (no
/// softplus threshold), with libm's correctly-rounded-or-1-ulp `expf`, `log1pf`, `tanhf`.
#[inline]
pub fn mish(x: f32) -> f32 {
    x * libm::tanhf(libm::log1pf(libm::expf(x)))
}

/// Mish over a slice, in place.
pub fn mish_inplace(x: &mut [f32]) {
    for v in x {
        *v = mish(*v);
    }
}

/// ReLU over a slice, in place (NaN stays NaN, as in PyTorch).
pub fn relu_inplace(x: &mut [f32]) {
    for v in x {
        if *v < 0.0 {
            *v = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn mish_matches_f64_reference() {
        // Reference: the same formula in float64 (libm's f64 functions), rounded once.
        let mut x = -30.0f32;
        while x < 30.0 {
            let r = x as f64 * libm::tanh(libm::log1p(libm::exp(x as f64)));
            let got = mish(x) as f64;
            assert!(
                (got - r).abs() <= 4.0 * f32::EPSILON as f64 * r.abs().max(1e-30),
                "mish({x}) = {got}, want {r}"
            );
            x += 0.013;
        }
        assert_eq!(mish(0.0), 0.0);
        assert_eq!(mish(100.0), 100.0);
        assert!(mish(-200.0) == 0.0 || mish(-200.0).abs() < 1e-30);
    }
    #[test]
    fn relu() {
        let mut v = [-1.0, 0.0, 2.0, -0.0];
        relu_inplace(&mut v);
        assert_eq!(v, [0.0, 0.0, 2.0, -0.0]);
    }
}
