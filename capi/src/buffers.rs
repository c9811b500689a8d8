//! Checks of caller buffers: (pointer, length) pairs checked for NULL, alignment and address
//! space before they become slices, and address ranges to test them for overlap.

use core::mem::{align_of, size_of};

use crate::status::Fail;

/// An address range [start, end).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub(crate) struct Span {
    pub(crate) start: usize,
    pub(crate) end: usize,
}

impl Span {
    pub(crate) fn of<T>(s: &[T]) -> Span {
        let start = s.as_ptr() as usize;
        Span {
            start,
            end: start + core::mem::size_of_val(s),
        }
    }
    pub(crate) fn overlaps(self, o: Span) -> bool {
        self.start < self.end && o.start < o.end && self.start < o.end && o.start < self.end
    }
}

/// Checks (pointer, length) for a slice of `T`: a NULL or any pointer with length 0 is the
/// empty slice; otherwise non-NULL, aligned for `T`, and not running past the address space.
pub(crate) fn check_raw<T>(p: *const T, len: usize, what: &'static str) -> Result<bool, Fail> {
    if len == 0 {
        return Ok(false);
    }
    if p.is_null() {
        return Err(Fail::Null(what));
    }
    if !(p as usize).is_multiple_of(align_of::<T>()) {
        return Err(Fail::Misaligned {
            what,
            align: align_of::<T>(),
        });
    }
    let size = size_of::<T>().max(1);
    match len.checked_mul(size) {
        Some(bytes)
            if bytes <= isize::MAX as usize && (p as usize).checked_add(bytes).is_some() =>
        {
            Ok(true)
        }
        _ => Err(Fail::TooLong(what)),
    }
}

/// The address range of (pointer, length) of `T`s, checked as [`check_raw`] does (empty for
/// length 0), before any reference to it exists.
pub(crate) fn raw_span<T>(p: *const T, len: usize, what: &'static str) -> Result<Span, Fail> {
    if !check_raw(p, len, what)? {
        return Ok(Span::default());
    }
    let start = p as usize;
    Ok(Span {
        start,
        end: start + len * size_of::<T>(),
    })
}

/// A caller slice (see [`check_raw`]); the caller guarantees `len` valid `T`s at `p`.
pub(crate) unsafe fn slice<'s, T>(
    p: *const T,
    len: usize,
    what: &'static str,
) -> Result<&'s [T], Fail> {
    Ok(if check_raw(p, len, what)? {
        // SAFETY: non-NULL, aligned, in the address space; valid for `len` per the contract.
        unsafe { core::slice::from_raw_parts(p, len) }
    } else {
        &[]
    })
}

/// A caller output slice (see [`check_raw`]).
pub(crate) unsafe fn slice_mut<'s, T>(
    p: *mut T,
    len: usize,
    what: &'static str,
) -> Result<&'s mut [T], Fail> {
    Ok(if check_raw(p, len, what)? {
        // SAFETY: as `slice`; writable and unaliased per the contract (overlaps are checked by
        // the callers against the buffers they know of).
        unsafe { core::slice::from_raw_parts_mut(p, len) }
    } else {
        &mut []
    })
}

pub(crate) unsafe fn bytes_mut<'s>(
    p: *mut u8,
    len: usize,
    what: &'static str,
) -> Result<&'s mut [u8], Fail> {
    unsafe { slice_mut(p, len, what) }
}
