//! wrist on a Cortex-M7: `thumbv7em-none-eabihf`, `core` only (built from rust-src), no heap,
//! booted by QEMU's `mps2-an500` board (tests/arm/cortex-m.sh does all of it).
//!
//! - The policy blob is linked into the image (`include_bytes!`, in a 64-byte-aligned wrapper, in
//!   its own `.policy` section: memory.x) and read in place: `Policy::new_trusted` borrows it, no
//!   copy. It must be signed by the key in `firmware-sim/image/trusted.pub` (the test key).
//! - The arena is a `static` (its size is the blob's planned arena, worked out by build.rs).
//! - One chunk of `select_action` on the same fixed inputs as the x86 image (firmware-sim/image):
//!   for step s = 0..=n_action_steps, frame byte i is `(i·31 + s·17) mod 251`, state[j] =
//!   100 + 10·s + j, and the chunk's initial noise element k is `libm::sinf(0.37·k as f32)`.
//! - Output is defmt over semihosting: each action as exact f32 bits, the arena and blob sizes
//!   and the stack high-water mark (the stack below the current SP is painted before the run and
//!   scanned after). Then QEMU exits through semihosting: 0 on success, 1 on an error (the
//!   runtime's typed error is printed first).
#![no_std]
#![no_main]

use core::panic::PanicInfo;
use cortex_m_rt::entry;
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};
use defmt_semihosting as _; // the global defmt logger: semihosting SYS_WRITE to stdout
use wrist_runtime::{Observation, Policy};

/// The keys whose blobs this image runs: the x86 image's (the test key of `wrist-tests`; a
/// malformed file fails the build). Replace with your own `wrist keygen` key for a real arm.
const TRUSTED_KEYS: [wrist_runtime::signature::PublicKey; 1] = [
    match wrist_runtime::signature::public_key_from_file(include_bytes!("../../image/trusted.pub"))
    {
        Some(k) => k,
        None => panic!("trusted.pub is not a wrist public key file (wrist keygen writes one)"),
    },
];

/// The lowest security counter this image accepts (anti-rollback: `wrist sign --counter`). A
/// real device keeps its minimum where an update cannot lower it (OTP fuses, a monotonic
/// counter) and raises it when it commits to a newer blob; the image fixes it at 1, so a blob
/// signed with counter 0 is refused as an older one.
const MIN_SECURITY_COUNTER: u32 = 1;

/// What the image trusts: the key above, no revoked key, counters from `MIN_SECURITY_COUNTER`.
const TRUST: wrist_runtime::blob::Trust<'static> =
    wrist_runtime::blob::Trust::keys(&TRUSTED_KEYS).min_counter(MIN_SECURITY_COUNTER);

#[repr(C, align(64))]
struct Aligned<T>(T);

const BLOB_LEN: usize = include_bytes!(concat!(env!("OUT_DIR"), "/policy.blob")).len();
/// The signed policy, in flash (the `.policy` section), read in place.
#[link_section = ".policy"]
static POLICY: Aligned<[u8; BLOB_LEN]> =
    Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/policy.blob")));

/// The blob's planned arena (build.rs asks the runtime on the host).
const ARENA_BYTES: usize = {
    let s = env!("WRIST_ARENA_BYTES").as_bytes();
    let mut n = 0usize;
    let mut i = 0;
    while i < s.len() {
        n = n * 10 + (s[i] - b'0') as usize;
        i += 1;
    }
    n
};
static mut ARENA: Aligned<[u8; ARENA_BYTES]> = Aligned([0; ARENA_BYTES]);

/// Input buffers (in .bss, not on the stack, so the stack figure is the runtime's own).
const MAX_FRAME: usize = 96 * 96 * 3;
const MAX_CHUNK: usize = 1024;
static mut FRAME: [u8; MAX_FRAME] = [0; MAX_FRAME];
static mut NOISE: [f32; MAX_CHUNK] = [0.0; MAX_CHUNK];

const PAINT: u32 = 0xA5A5_A5A5;
/// Bytes just below the painting function's SP left unpainted (its own frame stays valid).
const PAINT_MARGIN: usize = 64;

extern "C" {
    /// End of .bss/.uninit: the lowest address the stack may grow down to (cortex-m-rt).
    static mut __sheap: u32;
    /// The initial stack pointer: the top of RAM (cortex-m-rt).
    static _stack_start: u32;
}

fn fail(what: &str) -> ! {
    defmt::println!("error: {=str}", what);
    debug::exit(EXIT_FAILURE);
    loop {
        cortex_m::asm::bkpt();
    }
}

/// Paints [__sheap, SP - margin) with `PAINT`; returns the painted range (low, high).
#[inline(never)]
fn paint_stack() -> (usize, usize) {
    let sp = cortex_m::register::msp::read() as usize;
    let lo = (&raw mut __sheap) as usize;
    let hi = (sp - PAINT_MARGIN) & !3;
    let mut p = lo;
    while p < hi {
        // SAFETY: [lo, hi) lies between the end of .bss and below the live stack frames: no
        // object lives there; aligned word writes.
        unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
        p += 4;
    }
    (lo, hi)
}

/// Lowest painted word that was overwritten, from the bottom up.
fn stack_reached(lo: usize, hi: usize) -> usize {
    let mut p = lo;
    // SAFETY: reads the words painted above; aligned.
    while p < hi && unsafe { core::ptr::read_volatile(p as *const u32) } == PAINT {
        p += 4;
    }
    p
}

/// Loads the policy and runs one chunk on the fixed inputs. Kept out of `main` so its frame
/// (and everything it calls) lies in the painted region.
#[inline(never)]
fn run() -> Result<(), wrist_runtime::Error> {
    // SAFETY: single-threaded, no interrupts use these statics; each is borrowed once, here.
    let (arena, frame, noise) = unsafe {
        (
            &mut (*(&raw mut ARENA)).0,
            &mut *(&raw mut FRAME),
            &mut *(&raw mut NOISE),
        )
    };
    let blob: &'static [u8] = &POLICY.0;
    // room for ResNet18's 8 trunk blocks (a deeper trunk is refused by name): 3.9 KB per
    // encoder instead of the 16 KB that every torchvision ResNet needs
    let mut p = Policy::<8>::new_trusted_bounded(blob, arena, &TRUST)?;
    let cfg = p.config().clone();
    defmt::println!(
        "blob {=usize} bytes at {=usize:#010x} signed by trusted key {=u64:016x}, arena {=usize} of {=usize} bytes",
        blob.len(),
        blob.as_ptr() as usize,
        wrist_runtime::signature::key_id(&TRUSTED_KEYS[0]),
        p.plan().total_bytes,
        ARENA_BYTES
    );
    let fl = cfg.image.frame_bytes();
    let nl = cfg.chunk_len();
    let (sd, ad) = (cfg.state_dim as usize, cfg.action_dim as usize);
    if fl > MAX_FRAME || nl > MAX_CHUNK || sd > 32 || ad > 32 {
        fail("policy shapes larger than the image's input buffers");
    }
    for (k, v) in noise[..nl].iter_mut().enumerate() {
        *v = libm::sinf(0.37 * k as f32);
    }
    let mut state = [0.0f32; 32];
    let mut act = [0.0f32; 32];
    let mut bits = [0u32; 32];
    p.reset();
    for s in 0..=cfg.n_action_steps as usize {
        for (i, b) in frame[..fl].iter_mut().enumerate() {
            *b = ((i * 31 + s * 17) % 251) as u8;
        }
        for (j, v) in state[..sd].iter_mut().enumerate() {
            *v = 100.0 + 10.0 * s as f32 + j as f32;
        }
        p.select_action(
            &Observation {
                images: &[&frame[..fl]],
                state: &state[..sd],
                env_state: &[],
            },
            Some(&noise[..nl]),
            &mut act[..ad],
        )?;
        for (b, a) in bits.iter_mut().zip(&act[..ad]) {
            *b = a.to_bits();
        }
        defmt::println!("action {=usize} {=[?]:08x}", s, bits[..ad]);
    }
    Ok(())
}

#[entry]
fn main() -> ! {
    let (lo, hi) = paint_stack();
    let r = run();
    let reached = stack_reached(lo, hi);
    let top = (&raw const _stack_start) as usize;
    if let Err(e) = r {
        defmt::println!("error: {}", e);
        debug::exit(EXIT_FAILURE);
    } else {
        defmt::println!(
            "stack high-water {=usize} bytes (below main: {=usize}; {=usize} painted)",
            top - reached,
            hi + PAINT_MARGIN - reached,
            hi - lo
        );
        debug::exit(EXIT_SUCCESS);
    }
    loop {
        cortex_m::asm::bkpt();
    }
}

#[panic_handler]
fn panic(info: &PanicInfo<'_>) -> ! {
    defmt::println!("panic: {}", defmt::Display2Format(info));
    debug::exit(EXIT_FAILURE);
    loop {
        cortex_m::asm::bkpt();
    }
}
