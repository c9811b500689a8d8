//! Error text: messages written into C buffers (truncated at a UTF-8 character boundary,
//! NUL-terminated), and `wrist_policy_last_error`.

use core::ffi::c_char;
use core::fmt::{self, Write};

use crate::buffers::{bytes_mut, raw_span};
use crate::handle::{handle, wrist_policy};
use crate::panic_guard::guarded_value;

/// Writes formatted text into a C buffer: as much as fits, cut at a UTF-8 character boundary,
/// always NUL-terminated (when the buffer has room for the NUL); counts the full length.
pub(crate) struct CBuf<'b> {
    buf: &'b mut [u8],
    at: usize,
    total: usize,
    cut: bool,
}

impl<'b> CBuf<'b> {
    pub(crate) fn new(buf: &'b mut [u8]) -> Self {
        CBuf {
            buf,
            at: 0,
            total: 0,
            cut: false,
        }
    }
    /// Writes the terminating NUL; returns the full length of the text (without the NUL).
    pub(crate) fn finish(self) -> usize {
        if let Some(b) = self.buf.get_mut(self.at) {
            *b = 0;
        }
        self.total
    }
}

impl Write for CBuf<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        self.total = self.total.saturating_add(s.len());
        if self.cut {
            return Ok(());
        }
        // room for the text, keeping one byte for the NUL
        let room = self.buf.len().saturating_sub(1).saturating_sub(self.at);
        let mut n = s.len().min(room);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.buf[self.at..self.at + n].copy_from_slice(&s.as_bytes()[..n]);
        self.at += n;
        if n < s.len() {
            self.cut = true;
        }
        Ok(())
    }
}

/// Writes `text` into `buf` (`len` bytes; nothing when `buf` is NULL or `len` is 0); the full
/// length. The buffer was checked by the caller or is (NULL, any).
pub(crate) unsafe fn write_text(buf: *mut c_char, len: usize, text: &dyn fmt::Display) -> usize {
    let out: &mut [u8] = match bytes_mut(buf.cast::<u8>(), len, "err_buf") {
        Ok(b) => b,
        Err(_) => &mut [],
    };
    let mut w = CBuf::new(out);
    let _ = write!(w, "{text}");
    w.finish()
}

/// Writes the full text of the error of the policy's most recent failing call into `buf`
/// (`len` bytes; may be NULL when `len` is 0), NUL-terminated, truncated to fit at a UTF-8
/// character boundary; "" when no call has failed. Returns the length of the whole text
/// (without the NUL), as `snprintf` does: the text was cut when that is ≥ `len`. For a `p`
/// that is not a live policy it writes why; for a `buf` overlapping the policy's storage, blob
/// or arena it writes nothing and returns 0.
///
/// # Safety
/// `p` is a policy pointer (checked); `buf` points to `len` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn wrist_policy_last_error(
    p: *mut wrist_policy,
    buf: *mut c_char,
    len: usize,
) -> usize {
    guarded_value(0, || {
        let span = raw_span(buf, len, "buf").unwrap_or_default();
        let fail = match unsafe { handle(p) } {
            Ok(h) => {
                if h.borrowed.iter().any(|b| b.overlaps(span)) {
                    return 0;
                }
                h.last
            }
            Err(e) => Some(e),
        };
        match fail {
            Some(e) => unsafe { write_text(buf, len, &e) },
            None => unsafe { write_text(buf, len, &"") },
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_text_writer_truncates_at_a_char_boundary_and_terminates() {
        let mut b = [0xffu8; 6];
        let mut w = CBuf::new(&mut b);
        for piece in ["ab", "…", "c"] {
            let _ = w.write_str(piece);
        }
        assert_eq!(w.finish(), 6);
        // "ab…" needs 5 bytes + NUL = 6: fits exactly up to "ab…"? 2 + 3 = 5 ≤ 5.
        assert_eq!(&b, b"ab\xe2\x80\xa6\0");
        let mut b = [0xffu8; 4];
        let mut w = CBuf::new(&mut b);
        for piece in ["ab", "…", "c"] {
            let _ = w.write_str(piece);
        }
        assert_eq!(w.finish(), 6);
        assert_eq!(&b[..3], b"ab\0");
        let mut none: [u8; 0] = [];
        let w = CBuf::new(&mut none);
        assert_eq!(w.finish(), 0);
    }
}
