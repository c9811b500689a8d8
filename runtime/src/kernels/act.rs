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
    fn mish_values() {
        // Reference values: x * tanh(log1p(exp(x))) in float64, rounded to f32.
        let cases: [(f32, f64); 5] = [
            (0.0, 0.0),
            (1.0, 0.865_098_388_677_5),
            (-1.0, -0.303_401_368_330_1),
            (5.0, 4.999_329_299_739),
            (-20.0, -4.122_307_244_877e-8),
        ];
        for (x, want) in cases {
            let got = mish(x) as f64;
            assert!((got - want).abs() <= 2e-7 * want.abs().max(1e-6), "mish({x}) = {got}, want {want}");
        }
        assert_eq!(mish(100.0), 100.0);
    }
    #[test]
    fn relu() {
        let mut v = [-1.0, 0.0, 2.0, -0.0];
        relu_inplace(&mut v);
        assert_eq!(v, [0.0, 0.0, 2.0, -0.0]);
    }
}
