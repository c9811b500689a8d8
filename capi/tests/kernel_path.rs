//! `wrist_set_kernel_path` / `wrist_get_kernel_path`: the process-wide kernel choice (its own
//! test binary: the other tests must not see the path change under them).

use wrist_capi::wrist_kernel_path::*;
use wrist_capi::wrist_status::*;
use wrist_capi::*;
use wrist_runtime::kernels::{path, Path};

#[test]
fn kernel_path_is_set_refused_when_absent_and_restored_to_the_best() {
    let best = [Path::Avx512, Path::Avx2, Path::Neon]
        .into_iter()
        .find(|p| p.available())
        .unwrap_or(Path::Portable);
    assert_eq!(
        wrist_set_kernel_path(WRIST_KERNEL_PORTABLE as i32),
        WRIST_OK
    );
    assert_eq!(wrist_get_kernel_path(), WRIST_KERNEL_PORTABLE);
    assert_eq!(path(), Path::Portable);
    for (c, p) in [
        (WRIST_KERNEL_AVX2, Path::Avx2),
        (WRIST_KERNEL_AVX512, Path::Avx512),
        (WRIST_KERNEL_NEON, Path::Neon),
    ] {
        let s = wrist_set_kernel_path(c as i32);
        if p.available() {
            assert_eq!(s, WRIST_OK, "{p:?}");
            assert_eq!(wrist_get_kernel_path(), c);
        } else {
            assert_eq!(s, WRIST_ERR_UNSUPPORTED, "{p:?} is not on this machine");
        }
        assert_eq!(
            wrist_set_kernel_path(WRIST_KERNEL_PORTABLE as i32),
            WRIST_OK
        );
    }
    for bad in [-1, 5, i32::MAX] {
        assert_eq!(wrist_set_kernel_path(bad), WRIST_ERR_INVALID_ARGUMENT);
        assert_eq!(wrist_get_kernel_path(), WRIST_KERNEL_PORTABLE, "unchanged");
    }
    assert_eq!(wrist_set_kernel_path(WRIST_KERNEL_AUTO as i32), WRIST_OK);
    assert_eq!(path(), best);
    println!("best kernel path here: {best:?}");
}
