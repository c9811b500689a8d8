//! Progress bars for the long host-side phases (calibration), on stderr and only when stderr is
//! a terminal: redirected or piped output (CI logs) gets nothing, and stdout is never touched.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;

/// Whether a long phase shows a progress bar.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Progress {
    /// Never (the library's default: tests and other callers draw nothing).
    #[default]
    Hidden,
    /// On stderr when it is a terminal, nowhere otherwise (the `wrist` CLI).
    Terminal,
}

impl Progress {
    /// A bar of `len` steps with the message `what` (hidden unless [`Progress::Terminal`] and
    /// stderr is a terminal).
    pub fn bar(self, len: u64, what: &str) -> ProgressBar {
        if self == Progress::Hidden || !std::io::stderr().is_terminal() {
            return ProgressBar::hidden();
        }
        let style =
            ProgressStyle::with_template("{msg} [{wide_bar}] {pos}/{len} ({elapsed}, eta {eta})")
                .expect("a valid template")
                .progress_chars("=> ");
        // (drawn first on the first update, not here)
        ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr())
            .with_style(style)
            .with_message(what.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn hidden_draws_nothing() {
        let pb = Progress::Hidden.bar(10, "x");
        assert!(pb.is_hidden());
        pb.inc(3);
        assert_eq!(pb.position(), 3);
    }
}
