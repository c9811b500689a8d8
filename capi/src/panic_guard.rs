//! The panic guard: every call body runs under `catch_unwind`, so no panic crosses the C
//! boundary.

use std::panic::{catch_unwind, AssertUnwindSafe};

use crate::status::Fail;

/// Runs `f` under `catch_unwind`: a panic becomes `Fail::Panic(name)`.
pub(crate) fn guarded<R>(
    name: &'static str,
    f: impl FnOnce() -> Result<R, Fail>,
) -> Result<R, Fail> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(_) => Err(Fail::Panic(name)),
    }
}

/// Runs `f` under `catch_unwind` for a function returning a plain value: `fallback` on panic.
pub(crate) fn guarded_value<R>(fallback: R, f: impl FnOnce() -> R) -> R {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or(fallback)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::status::{code, wrist_status};

    #[test]
    fn a_panic_becomes_the_panic_status() {
        let r: Result<(), Fail> = guarded("f", || panic!("boom"));
        assert_eq!(r, Err(Fail::Panic("f")));
        assert_eq!(code(r), wrist_status::WRIST_ERR_PANIC);
    }
}
