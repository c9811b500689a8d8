//! Neural-collapse (NC) metrics of class-labelled features, streamed in `O(C·d)` memory.
//!
//! A diagnostic of how strongly the encoder's features cluster by class (for Push-T: the RePo
//! classes of `firmware-sim`'s `repo` module). Samples are pushed one at a time into a
//! [`NcAccumulator`] that keeps, per class, the sample count, the running mean (Welford) and the
//! running sum of squared deviations from it, plus the running global mean, all in `f64`, in
//! storage the caller provides ([`storage_len`] values). Nothing is allocated; memory is
//! `C·(d + 2) + d` values for `C` classes of `d`-dimensional features, for any number of samples.
//!
//! # Definitions
//!
//! For features `f` with labels `c`: class means `μ_c`, the global mean `μ` over **all** samples,
//! centred means `μ̃_c = μ_c − μ`, within-class variation
//! `σ_c² = 1/(M_c − 1) · Σ_{f in c} ‖f − μ_c‖²` (sample variance, summed over the `d` features).
//!
//! * `CDNV_{c,c'} = (σ_c² + σ_c'²) / (2 ‖μ̃_c − μ̃_c'‖²)`; **CDNV** = mean over pairs `c ≠ c'`.
//! * **STDNorm** = `std({‖μ̃_c‖}) / mean({‖μ̃_c‖})`.
//! * **STDAngle** = `std({cos(μ̃_c, μ̃_c')})` over pairs `c ≠ c'`.
//! * **NC loss** = `0.1·CDNV + 10·(STDNorm + STDAngle)` ([`CDNV_WEIGHT`], [`STD_WEIGHT`]).
//!
//! # Choices the definitions leave open (fixed here)
//!
//! * **Pairs are unordered** (`c < c'`, each pair once). For the CDNV mean and the population
//!   std of cosines this gives the same numbers as ordered pairs (every value appears twice).
//! * **Population standard deviation** (divide by the number of values, numpy's `ddof=0`) for
//!   STDNorm (over classes) and STDAngle (over pairs). `σ_c²` keeps the `1/(M_c − 1)` of the
//!   definition.
//! * **Which classes count.** A class with fewer than [`MIN_CLASS_SAMPLES`] = 2 samples has no
//!   `σ_c²`: empty classes and single-sample classes are left out of all three metrics (not
//!   counted as classes, not paired). Their samples still enter the global mean `μ` (it is the
//!   mean over all samples). [`NcMetrics::classes`] says how many classes were used,
//!   [`NcMetrics::singleton_classes`] how many single-sample classes were left out. Fewer than two
//!   usable classes is [`NcError::TooFewClasses`].
//! * **Degenerate geometry.** A pair whose class means coincide (`‖μ̃_c − μ̃_c'‖ = 0`) has
//!   `CDNV_{c,c'} = +∞` (the classes are not separated), so CDNV is `+∞`. A zero centred mean has
//!   cosine 0 with every other class. If every centred mean is zero, STDNorm is 0.
//! * `cos` and `‖·‖` are Euclidean over the `d` features; features are not normalised.
//!
//! The metrics are invariant to a common shift, rotation and scale of the features (CDNV, STDNorm
//! and STDAngle are ratios). A perfectly collapsed configuration — every sample at its class mean,
//! class means at the vertices of a simplex equiangular tight frame — gives 0 for all three.
#![forbid(unsafe_code)]

use core::fmt;

/// Most classes an accumulator is meant for (6 bins per axis of a 3-D RePo label: 6³).
pub const MAX_CLASSES: usize = 216;
/// Largest feature dimension: the runtime's feature limit, 2 × [`wrist_runtime::config::MAX_KEYPOINTS`].
pub const MAX_DIM: usize = 2 * wrist_runtime::config::MAX_KEYPOINTS;
/// Classes with fewer samples than this are left out of the metrics (no within-class variance).
pub const MIN_CLASS_SAMPLES: u64 = 2;
/// Weight of CDNV in the NC loss.
pub const CDNV_WEIGHT: f64 = 0.1;
/// Weight of STDNorm + STDAngle in the NC loss.
pub const STD_WEIGHT: f64 = 10.0;

/// Storage (`f64` values) an accumulator for `classes` classes of `dim` features needs:
/// `dim` for the global mean, then per class a count, a sum of squared deviations and `dim` mean values.
pub const fn storage_len(classes: usize, dim: usize) -> usize {
    classes * (dim + 2) + dim
}

/// What can go wrong building an accumulator, adding a sample or computing the metrics.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum NcError {
    /// `classes` or `dim` is 0 or above [`MAX_CLASSES`] / [`MAX_DIM`].
    Size {
        /// Which size.
        what: &'static str,
        /// The size given.
        got: usize,
        /// The largest allowed.
        max: usize,
    },
    /// The storage slice has the wrong length.
    Storage {
        /// [`storage_len`] of the sizes.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A sample has the wrong number of features.
    Dim {
        /// The accumulator's feature dimension.
        expected: usize,
        /// Features given.
        got: usize,
    },
    /// A class label is out of range.
    Class {
        /// The label given.
        class: usize,
        /// Number of classes.
        classes: usize,
    },
    /// A sample holds NaN or ±∞ (nothing was added).
    NonFinite,
    /// Fewer than two classes have at least [`MIN_CLASS_SAMPLES`] samples.
    TooFewClasses {
        /// Classes with enough samples.
        usable: usize,
    },
}

impl fmt::Display for NcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            NcError::Size { what, got, max } => write!(f, "{what} {got} must be in 1..={max}"),
            NcError::Storage { expected, got } => {
                write!(f, "NC storage has {got} values, expected {expected}")
            }
            NcError::Dim { expected, got } => {
                write!(f, "sample has {got} features, expected {expected}")
            }
            NcError::Class { class, classes } => {
                write!(f, "class {class} out of range (classes 0..{classes})")
            }
            NcError::NonFinite => write!(f, "sample holds NaN or infinity"),
            NcError::TooFewClasses { usable } => write!(
                f,
                "{usable} classes with at least {MIN_CLASS_SAMPLES} samples; NC metrics need 2"
            ),
        }
    }
}

impl core::error::Error for NcError {}

/// The metrics of the samples seen so far.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NcMetrics {
    /// Mean class-distance normalised variance over unordered pairs of used classes.
    pub cdnv: f64,
    /// Population std of the centred-mean norms over their mean.
    pub std_norm: f64,
    /// Population std of the pairwise cosines of centred means.
    pub std_angle: f64,
    /// `0.1·cdnv + 10·(std_norm + std_angle)`.
    pub nc_loss: f64,
    /// Classes used (at least [`MIN_CLASS_SAMPLES`] samples).
    pub classes: usize,
    /// Classes with exactly one sample (left out).
    pub singleton_classes: usize,
    /// All samples (they all enter the global mean).
    pub samples: u64,
    /// Samples in the used classes.
    pub samples_used: u64,
    /// Mean of `σ_c²` over the used classes.
    pub mean_within_variance: f64,
    /// Mean of `‖μ̃_c‖` over the used classes.
    pub mean_norm: f64,
}

/// Welford running mean and sum of squared deviations of a scalar stream.
#[derive(Clone, Copy, Default)]
struct Scalar {
    n: u64,
    mean: f64,
    m2: f64,
}

impl Scalar {
    fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }
    /// Population standard deviation.
    fn std(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            libm::sqrt((self.m2 / self.n as f64).max(0.0))
        }
    }
}

/// Streaming NC accumulator over `classes` classes of `dim` features, in caller storage.
pub struct NcAccumulator<'s> {
    classes: usize,
    dim: usize,
    samples: u64,
    store: &'s mut [f64],
}

const COUNT: usize = 0;
const M2: usize = 1;
const MEAN: usize = 2;

impl<'s> NcAccumulator<'s> {
    /// An empty accumulator; `storage` must hold exactly [`storage_len`]`(classes, dim)` values
    /// (their contents are overwritten).
    pub fn new(classes: usize, dim: usize, storage: &'s mut [f64]) -> Result<Self, NcError> {
        if classes == 0 || classes > MAX_CLASSES {
            return Err(NcError::Size {
                what: "classes",
                got: classes,
                max: MAX_CLASSES,
            });
        }
        if dim == 0 || dim > MAX_DIM {
            return Err(NcError::Size {
                what: "dim",
                got: dim,
                max: MAX_DIM,
            });
        }
        let expected = storage_len(classes, dim);
        if storage.len() != expected {
            return Err(NcError::Storage {
                expected,
                got: storage.len(),
            });
        }
        let mut a = NcAccumulator {
            classes,
            dim,
            samples: 0,
            store: storage,
        };
        a.reset();
        Ok(a)
    }

    /// Forgets every sample.
    pub fn reset(&mut self) {
        self.store.fill(0.0);
        self.samples = 0;
    }

    /// Number of classes.
    pub fn classes(&self) -> usize {
        self.classes
    }

    /// Feature dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Samples added so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    fn slot(&self, c: usize) -> &[f64] {
        let w = self.dim + 2;
        &self.store[self.dim + c * w..self.dim + (c + 1) * w]
    }

    /// Samples of class `c` (0 when out of range).
    pub fn count(&self, c: usize) -> u64 {
        if c < self.classes {
            self.slot(c)[COUNT] as u64
        } else {
            0
        }
    }

    /// The running mean of class `c` (`None` when out of range or empty).
    pub fn class_mean(&self, c: usize) -> Option<&[f64]> {
        (self.count(c) > 0).then(|| &self.slot(c)[MEAN..])
    }

    /// The running mean over all samples (zeros before the first).
    pub fn global_mean(&self) -> &[f64] {
        &self.store[..self.dim]
    }

    /// `σ_c²` of class `c` (`None` with fewer than [`MIN_CLASS_SAMPLES`] samples).
    pub fn within_variance(&self, c: usize) -> Option<f64> {
        let n = self.count(c);
        (n >= MIN_CLASS_SAMPLES).then(|| self.slot(c)[M2] / (n - 1) as f64)
    }

    /// Adds one `f32` sample of class `class` (checked before anything changes).
    pub fn push(&mut self, class: usize, x: &[f32]) -> Result<(), NcError> {
        self.check(class, x.len(), x.iter().all(|v| v.is_finite()))?;
        self.add(class, x.iter().map(|&v| v as f64));
        Ok(())
    }

    /// Adds one `f64` sample of class `class` (checked before anything changes).
    pub fn push_f64(&mut self, class: usize, x: &[f64]) -> Result<(), NcError> {
        self.check(class, x.len(), x.iter().all(|v| v.is_finite()))?;
        self.add(class, x.iter().copied());
        Ok(())
    }

    fn check(&self, class: usize, len: usize, finite: bool) -> Result<(), NcError> {
        if class >= self.classes {
            return Err(NcError::Class {
                class,
                classes: self.classes,
            });
        }
        if len != self.dim {
            return Err(NcError::Dim {
                expected: self.dim,
                got: len,
            });
        }
        if !finite {
            return Err(NcError::NonFinite);
        }
        Ok(())
    }

    fn add(&mut self, class: usize, x: impl Iterator<Item = f64> + Clone) {
        self.samples += 1;
        let n_all = self.samples as f64;
        let dim = self.dim;
        let (global, classes) = self.store.split_at_mut(dim);
        for (g, v) in global.iter_mut().zip(x.clone()) {
            *g += (v - *g) / n_all;
        }
        let w = dim + 2;
        let s = &mut classes[class * w..(class + 1) * w];
        s[COUNT] += 1.0;
        let n = s[COUNT];
        let (head, mean) = s.split_at_mut(MEAN);
        let mut m2 = 0.0;
        for (m, v) in mean.iter_mut().zip(x) {
            let d = v - *m;
            *m += d / n;
            m2 += d * (v - *m);
        }
        head[M2] += m2;
    }

    fn usable(&self, c: usize) -> bool {
        self.count(c) >= MIN_CLASS_SAMPLES
    }

    fn centred_norm(&self, c: usize) -> f64 {
        let g = self.global_mean();
        let m = &self.slot(c)[MEAN..];
        let s: f64 = m.iter().zip(g).map(|(a, b)| (a - b) * (a - b)).sum();
        libm::sqrt(s)
    }

    /// The metrics of the samples so far (`O(C²·d)` time, no storage).
    pub fn metrics(&self) -> Result<NcMetrics, NcError> {
        let mut usable = 0usize;
        let mut singletons = 0usize;
        let mut used = 0u64;
        let mut norms = Scalar::default();
        let mut within = Scalar::default();
        for c in 0..self.classes {
            match self.count(c) {
                0 => {}
                1 => singletons += 1,
                n => {
                    usable += 1;
                    used += n;
                    norms.push(self.centred_norm(c));
                    within.push(self.within_variance(c).unwrap_or(0.0));
                }
            }
        }
        if usable < 2 {
            return Err(NcError::TooFewClasses { usable });
        }
        let g = self.global_mean();
        let mut cdnv_sum = 0.0;
        let mut pairs = 0u64;
        let mut cos = Scalar::default();
        for a in 0..self.classes {
            if !self.usable(a) {
                continue;
            }
            let ma = &self.slot(a)[MEAN..];
            let va = self.within_variance(a).unwrap_or(0.0);
            for b in a + 1..self.classes {
                if !self.usable(b) {
                    continue;
                }
                let mb = &self.slot(b)[MEAN..];
                let vb = self.within_variance(b).unwrap_or(0.0);
                let (mut d2, mut dot, mut na, mut nb) = (0.0, 0.0, 0.0, 0.0);
                for ((x, y), m) in ma.iter().zip(mb).zip(g) {
                    let (p, q) = (x - m, y - m);
                    d2 += (x - y) * (x - y);
                    dot += p * q;
                    na += p * p;
                    nb += q * q;
                }
                cdnv_sum += if d2 > 0.0 {
                    (va + vb) / (2.0 * d2)
                } else {
                    f64::INFINITY
                };
                pairs += 1;
                let den = libm::sqrt(na) * libm::sqrt(nb);
                cos.push(if den > 0.0 { dot / den } else { 0.0 });
            }
        }
        let cdnv = cdnv_sum / pairs as f64;
        let std_norm = if norms.mean > 0.0 {
            norms.std() / norms.mean
        } else {
            0.0
        };
        let std_angle = cos.std();
        Ok(NcMetrics {
            cdnv,
            std_norm,
            std_angle,
            nc_loss: CDNV_WEIGHT * cdnv + STD_WEIGHT * (std_norm + std_angle),
            classes: usable,
            singleton_classes: singletons,
            samples: self.samples,
            samples_used: used,
            mean_within_variance: within.mean,
            mean_norm: norms.mean,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_inputs_are_checked() {
        let mut s = [0.0; storage_len(3, 2)];
        assert!(matches!(
            NcAccumulator::new(3, 2, &mut s[1..]),
            Err(NcError::Storage { .. })
        ));
        assert!(matches!(
            NcAccumulator::new(0, 2, &mut s),
            Err(NcError::Size { .. })
        ));
        let mut a = NcAccumulator::new(3, 2, &mut s).unwrap();
        assert_eq!(
            a.push(3, &[0.0, 0.0]),
            Err(NcError::Class {
                class: 3,
                classes: 3
            })
        );
        assert_eq!(
            a.push(0, &[0.0]),
            Err(NcError::Dim {
                expected: 2,
                got: 1
            })
        );
        assert_eq!(a.push(0, &[f32::NAN, 0.0]), Err(NcError::NonFinite));
        assert_eq!(a.samples(), 0);
        a.push(0, &[1.0, 0.0]).unwrap();
        a.push(0, &[1.0, 0.0]).unwrap();
        a.push(1, &[0.0, 1.0]).unwrap();
        assert_eq!(a.metrics(), Err(NcError::TooFewClasses { usable: 1 }));
    }

    #[test]
    fn two_classes_by_hand() {
        // Class 0: (0,0), (2,0) → mean (1,0), σ² = 2. Class 1: (0,4), (0,6) → mean (0,5), σ² = 2.
        let mut s = [0.0; storage_len(2, 2)];
        let mut a = NcAccumulator::new(2, 2, &mut s).unwrap();
        for (c, x) in [
            (0, [0.0, 0.0]),
            (1, [0.0, 4.0]),
            (0, [2.0, 0.0]),
            (1, [0.0, 6.0]),
        ] {
            a.push_f64(c, &x).unwrap();
        }
        let m = a.metrics().unwrap();
        // ‖μ_0 − μ_1‖² = 26 → CDNV = 4 / 52; two classes: equal norms, one cosine (−1).
        assert!((m.cdnv - 4.0 / 52.0).abs() < 1e-15);
        assert!(m.std_norm.abs() < 1e-15 && m.std_angle == 0.0);
        assert!((m.nc_loss - 0.1 * 4.0 / 52.0).abs() < 1e-15);
        assert_eq!((m.classes, m.samples, m.samples_used), (2, 4, 4));
    }

    #[test]
    fn coincident_means_give_infinite_cdnv() {
        let mut s = [0.0; storage_len(2, 1)];
        let mut a = NcAccumulator::new(2, 1, &mut s).unwrap();
        for (c, x) in [(0, -1.0), (0, 1.0), (1, -1.0), (1, 1.0)] {
            a.push_f64(c, &[x]).unwrap();
        }
        assert_eq!(a.metrics().unwrap().cdnv, f64::INFINITY);
    }
}
