//! Calibration probe: with the `probe` feature (host only, implies `std`), every convolution
//! and linear call reports its [`Call`] (input, geometry, weights) to a hook the caller installs
//! on its own thread. The converter uses it to collect the inputs each layer sees on
//! calibration frames (`wrist convert --calibrate`). Without the feature, `report` is empty
//! and the kernels carry no trace of it. With it and no hook installed, each call costs one
//! thread-local read; the work stays a function of the shapes only.
#![forbid(unsafe_code)]

use super::gemm::Call;

#[cfg(feature = "probe")]
type Hook = std::boxed::Box<dyn FnMut(&Call<'_>)>;

#[cfg(feature = "probe")]
std::thread_local! {
    static HOOK: core::cell::RefCell<Option<Hook>> = const { core::cell::RefCell::new(None) };
}

/// Installs `hook` on this thread (replacing any other) and returns the one it replaces. Each
/// kernel call reports before it computes; a transposed conv reports once per phase, whose
/// weights start at [`Call::wbase`].
#[cfg(feature = "probe")]
pub fn set_hook(hook: Option<Hook>) -> Option<Hook> {
    HOOK.with(|h| core::mem::replace(&mut *h.borrow_mut(), hook))
}

/// Reports a call to this thread's hook, if one is installed.
#[inline(always)]
pub(crate) fn report(c: &Call<'_>) {
    #[cfg(feature = "probe")]
    HOOK.with(|h| {
        if let Some(f) = h.borrow_mut().as_mut() {
            f(c)
        }
    });
    #[cfg(not(feature = "probe"))]
    let _ = c;
}

#[cfg(all(test, feature = "probe"))]
mod tests {
    use super::*;
    use crate::layout::Conv2dShape;
    use crate::weights::Weights;
    use std::{rc::Rc, vec, vec::Vec};

    #[test]
    fn every_conv_kind_reports_its_input_and_weights() {
        type Seen = Vec<(usize, usize, usize, usize)>;
        let seen: Rc<core::cell::RefCell<Seen>> = Rc::default();
        let s2 = seen.clone();
        set_hook(Some(std::boxed::Box::new(move |c: &Call<'_>| {
            let p = match c.w {
                Weights::F32(w) => w.as_ptr() as usize,
                _ => 0,
            };
            s2.borrow_mut()
                .push((p, c.wbase, c.g.cin * c.g.h * c.g.w, c.x.len()));
        })));
        let w = vec![0.5f32; 16 * 3 * 9];
        let x = vec![1.0f32; 3 * 5 * 5];
        let s = Conv2dShape {
            cin: 3,
            h: 5,
            w: 5,
            cout: 2,
            k: 3,
            stride: 1,
            pad: 1,
        };
        let mut scratch = vec![0.0; crate::layout::conv2d_scratch_len(&s)];
        let mut y = vec![0.0; s.out_len()];
        crate::kernels::conv2d_padded(&x, s, &Weights::F32(&w), None, &mut scratch, &mut y);
        let wl = vec![0.25f32; 16 * 4];
        let mut yl = vec![0.0; 3];
        crate::kernels::linear(&[1.0, 2.0, 3.0, 4.0], &Weights::F32(&wl), None, &mut yl);
        let wt = vec![0.1f32; 16 * 3 * 4];
        let xt = vec![1.0f32; 3 * 4];
        let mut st = vec![0.0; crate::layout::conv1d_scratch(3, 4, 1)];
        let mut yt = vec![0.0; 2 * 8];
        crate::kernels::conv_transpose1d_k4s2p1(
            &xt,
            3,
            4,
            &Weights::F32(&wt),
            &[0.0; 2],
            &mut st,
            &mut yt,
        );
        set_hook(None);
        let seen = seen.borrow();
        // the padded conv reports once, on the padded (3, 7, 7) input; linear once; the
        // transposed conv once per phase (the odd phase's weights start after the even's)
        assert_eq!(seen.len(), 4, "{seen:?}");
        assert_eq!(seen[0], (w.as_ptr() as usize, 0, 3 * 7 * 7, 3 * 7 * 7));
        assert_eq!(seen[1], (wl.as_ptr() as usize, 0, 4, 4));
        assert_eq!(seen[2], (wt.as_ptr() as usize, 0, 3 * 6, 3 * 6));
        assert_eq!(seen[3], (wt.as_ptr() as usize, 3 * 2 * 16, 3 * 6, 3 * 6));
        // with no hook nothing is reported (and nothing panics)
        crate::kernels::linear(&[1.0, 2.0, 3.0, 4.0], &Weights::F32(&wl), None, &mut yl);
        assert_eq!(seen.len(), 4);
    }
}
