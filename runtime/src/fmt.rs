//! Logging shim: routes `debug!` to defmt when the `defmt` feature is on, else to nothing.
#![allow(unused_macros)]

macro_rules! debug {
    ($($arg:tt)*) => {{
        #[cfg(feature = "defmt")]
        ::defmt::debug!($($arg)*);
    }};
}
#[allow(unused_imports)]
pub(crate) use debug;
