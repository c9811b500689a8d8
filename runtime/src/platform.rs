//! Platform seams: what the runtime needs from the device, as traits. The simulator provides
//! host implementations (std clock, simulated camera and actuator); firmware provides its own.
#![forbid(unsafe_code)]

/// A monotonic microsecond clock, used only to report latencies and to measure costs for the
/// budget planner (never to decide what a call computes, so results do not depend on it).
pub trait Clock {
    /// Microseconds since an arbitrary fixed origin.
    fn now_us(&self) -> u64;
}

/// A clock that always reads 0: no timing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoClock;

impl Clock for NoClock {
    fn now_us(&self) -> u64 {
        0
    }
}

/// The host's monotonic clock (`std::time::Instant`), from its creation (`std` only).
#[cfg(any(test, feature = "std"))]
#[derive(Clone, Copy, Debug)]
pub struct StdClock(std::time::Instant);

#[cfg(any(test, feature = "std"))]
impl Default for StdClock {
    fn default() -> Self {
        StdClock(std::time::Instant::now())
    }
}

#[cfg(any(test, feature = "std"))]
impl Clock for StdClock {
    fn now_us(&self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
}

/// Where frames come from.
pub trait Camera {
    /// Why a capture can fail.
    type Error;
    /// Writes the current H·W·3 u8 HWC frame into `frame`.
    fn capture(&mut self, frame: &mut [u8]) -> Result<(), Self::Error>;
}

/// Where actions go.
pub trait Actuator {
    /// Why a command can fail.
    type Error;
    /// Sends one unnormalised action (e.g. an absolute pusher target).
    fn command(&mut self, action: &[f32]) -> Result<(), Self::Error>;
}
