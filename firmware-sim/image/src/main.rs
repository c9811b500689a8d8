//! The wrist firmware image: `#![no_std]`, `#![no_main]`, no libc, no heap. It reads a policy
//! blob from standard input into a `static` buffer (raw `read` system calls), keeps the arena in
//! a `static`, runs one chunk of `select_action` on fixed inputs on its own painted stack, and
//! reports the actions (exact f32 bits), the arena and blob sizes and the stack high-water mark
//! with raw `write` system calls. Linux x86_64 only (the one target this project has).
//!
//! It loads only blobs signed by the key in `trusted.pub` (embedded at build time,
//! `Policy::new_trusted`): an unsigned blob, a blob signed by another key or an altered byte
//! makes it print the runtime's error and exit 1. The committed `trusted.pub` is the test key of
//! `wrist-tests` (`test_signing_key`, whose secret is in the repository): replace it with the
//! `.pub` file of your own `wrist keygen` before building an image for a real arm.
//!
//! Fixed inputs (the host test reproduces them): for step s = 0..=n_action_steps, frame byte i is
//! `(i·31 + s·17) mod 251`, state[j] = 100 + 10·s + j, and the chunk's initial noise element k is
//! `sin(0.37·k)` computed as `libm::sinf(0.37 * k as f32)`.
#![no_std]
#![no_main]

use core::fmt::Write;
use core::panic::PanicInfo;
use wrist_runtime::{Observation, Policy};

/// The keys whose blobs this image runs (a malformed `trusted.pub` fails the build).
/// Trunk blocks the image's policy has room for: 8, ResNet18's (a blob with a deeper trunk is
/// refused by name); `wrist_runtime::config::MAX_BLOCKS` takes every torchvision ResNet, at
/// 16 KB per encoder instead of 3.9 KB.
const TRUNK_BLOCKS: usize = 8;

const TRUSTED_KEYS: [wrist_runtime::signature::PublicKey; 1] = [
    match wrist_runtime::signature::public_key_from_file(include_bytes!("../trusted.pub")) {
        Some(k) => k,
        None => panic!("trusted.pub is not a wrist public key file (wrist keygen writes one)"),
    },
];

/// The lowest security counter this image accepts (anti-rollback: `wrist sign --counter`). A
/// real device keeps its minimum where an update cannot lower it (OTP fuses, a monotonic
/// counter) and raises it when it commits to a newer blob; the image fixes it at 1, so a blob
/// signed with counter 0 is refused as an older one.
const MIN_SECURITY_COUNTER: u32 = 1;

/// A key this image once trusted and has revoked (`revoked.pub`, the public half of
/// `wrist_tests::revoked_signing_key`): it is in the trusted list too, and still refused,
/// as a device refuses a leaked key until its firmware drops it.
const REVOKED_KEYS: [wrist_runtime::signature::PublicKey; 1] = [
    match wrist_runtime::signature::public_key_from_file(include_bytes!("../revoked.pub")) {
        Some(k) => k,
        None => panic!("revoked.pub is not a wrist public key file"),
    },
];

const TRUST_LIST: [wrist_runtime::signature::PublicKey; 2] = [TRUSTED_KEYS[0], REVOKED_KEYS[0]];

/// What the image trusts: the key above, not the revoked one, counters from
/// `MIN_SECURITY_COUNTER`.
const TRUST: wrist_runtime::blob::Trust<'static> = wrist_runtime::blob::Trust::keys(&TRUST_LIST)
    .revoked(&REVOKED_KEYS)
    .min_counter(MIN_SECURITY_COUNTER);

/// Largest blob the image reads (the ResNet18 trunk alone is 45 MB of f32).
const BLOB_CAP: usize = 96 << 20;
/// Arena (must be at least what the blob's header asks for).
const ARENA_CAP: usize = 8 << 20;
/// The stack the runtime runs on, painted with `PAINT` to measure its high-water mark.
const STACK_SIZE: usize = 1 << 20;
const PAINT: u8 = 0xA5;
const MAX_FRAME: usize = 256 * 256 * 3;

#[repr(C, align(64))]
struct Aligned<const N: usize>([u8; N]);

static mut BLOB: Aligned<BLOB_CAP> = Aligned([0; BLOB_CAP]);
static mut ARENA: Aligned<ARENA_CAP> = Aligned([0; ARENA_CAP]);
static mut STACK: Aligned<STACK_SIZE> = Aligned([0; STACK_SIZE]);
static mut FRAME: [u8; MAX_FRAME] = [0; MAX_FRAME];
static mut BLOB_LEN: usize = 0;
static mut EXIT_CODE: i32 = 0;

mod sys {
    //! Raw Linux x86_64 system calls.
    use core::arch::asm;

    pub fn write(fd: i32, buf: &[u8]) -> isize {
        let ret: isize;
        // SAFETY: syscall 1 (write) reads `buf.len()` bytes from a valid slice; rcx and r11 are
        // clobbered by the syscall instruction and declared so.
        unsafe {
            asm!("syscall", inlateout("rax") 1isize => ret, in("rdi") fd as isize, in("rsi") buf.as_ptr(),
                 in("rdx") buf.len(), lateout("rcx") _, lateout("r11") _, options(nostack));
        }
        ret
    }

    pub fn read(fd: i32, buf: &mut [u8]) -> isize {
        let ret: isize;
        // SAFETY: syscall 0 (read) writes at most `buf.len()` bytes into a valid mutable slice.
        unsafe {
            asm!("syscall", inlateout("rax") 0isize => ret, in("rdi") fd as isize, in("rsi") buf.as_mut_ptr(),
                 in("rdx") buf.len(), lateout("rcx") _, lateout("r11") _, options(nostack));
        }
        ret
    }

    pub fn exit(code: i32) -> ! {
        // SAFETY: syscall 231 (exit_group) does not return.
        unsafe {
            asm!("syscall", in("rax") 231isize, in("rdi") code as isize, options(noreturn, nostack));
        }
    }
}

/// A fixed-capacity text buffer for `core::fmt`.
struct Out {
    buf: [u8; 512],
    len: usize,
}
impl Write for Out {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let b = s.as_bytes();
        if self.len + b.len() > self.buf.len() {
            self.flush();
        }
        let n = b.len().min(self.buf.len());
        self.buf[self.len..self.len + n].copy_from_slice(&b[..n]);
        self.len += n;
        Ok(())
    }
}
impl Out {
    const fn new() -> Self {
        Out {
            buf: [0; 512],
            len: 0,
        }
    }
    fn flush(&mut self) {
        let mut off = 0;
        while off < self.len {
            let n = sys::write(1, &self.buf[off..self.len]);
            if n <= 0 {
                break;
            }
            off += n as usize;
        }
        self.len = 0;
    }
}

fn fail(msg: &dyn core::fmt::Display) -> ! {
    let mut o = Out::new();
    let _ = writeln!(o, "error: {msg}");
    o.flush();
    sys::exit(1)
}

/// Runs on the painted stack: load the policy, run one chunk, print the actions.
extern "C" fn run() {
    // SAFETY: single-threaded program; these statics are only touched here and in `_start`
    // before and after this function, never concurrently.
    let (blob, arena, frame) = unsafe {
        let n = BLOB_LEN;
        (
            &(&(*core::ptr::addr_of!(BLOB)).0)[..n],
            &mut (*core::ptr::addr_of_mut!(ARENA)).0,
            &mut *core::ptr::addr_of_mut!(FRAME),
        )
    };
    let mut o = Out::new();
    let mut p = match Policy::<TRUNK_BLOCKS>::new_trusted_bounded(blob, arena, &TRUST) {
        Ok(p) => p,
        Err(e) => fail(&e),
    };
    let cfg = p.config().clone();
    let fl = cfg.image.frame_bytes();
    if fl > MAX_FRAME {
        fail(&"frame larger than the image's frame buffer");
    }
    let _ = writeln!(
        o,
        "blob {} bytes signed by trusted key {:016x}, arena {} of {} bytes",
        blob.len(),
        wrist_runtime::signature::key_id(&TRUSTED_KEYS[0]),
        p.plan().total_bytes,
        ARENA_CAP
    );
    let mut noise = [0.0f32; 4096];
    let nl = cfg.chunk_len();
    if nl > noise.len() {
        fail(&"chunk larger than the image's noise buffer");
    }
    for (k, v) in noise[..nl].iter_mut().enumerate() {
        *v = libm::sinf(0.37 * k as f32);
    }
    let mut state = [0.0f32; 32];
    let mut act = [0.0f32; 32];
    let (sd, ad) = (cfg.state_dim as usize, cfg.action_dim as usize);
    p.reset();
    for s in 0..=cfg.n_action_steps as usize {
        for (i, b) in frame[..fl].iter_mut().enumerate() {
            *b = ((i * 31 + s * 17) % 251) as u8;
        }
        for (j, v) in state[..sd].iter_mut().enumerate() {
            *v = 100.0 + 10.0 * s as f32 + j as f32;
        }
        let r = p.select_action(
            &Observation {
                images: &[&frame[..fl]],
                state: &state[..sd],
                env_state: &[],
            },
            Some(&noise[..nl]),
            &mut act[..ad],
        );
        if let Err(e) = r {
            fail(&e);
        }
        let _ = write!(o, "action {s}");
        for a in &act[..ad] {
            let _ = write!(o, " {:08x}", a.to_bits());
        }
        let _ = writeln!(o);
    }
    o.flush();
}

#[no_mangle]
pub extern "C" fn _start() -> ! {
    // Read the blob from stdin into the static buffer.
    // SAFETY: single-threaded; nothing else holds references to BLOB yet.
    let buf = unsafe { &mut (*core::ptr::addr_of_mut!(BLOB)).0 };
    let mut n = 0usize;
    loop {
        if n == buf.len() {
            fail(&"blob larger than the image's 96 MiB buffer");
        }
        let r = sys::read(0, &mut buf[n..]);
        if r < 0 {
            fail(&"read from stdin failed");
        }
        if r == 0 {
            break;
        }
        n += r as usize;
    }
    // SAFETY: as above.
    unsafe { BLOB_LEN = n };

    // Paint the stack, switch to it, run, switch back, measure.
    // SAFETY: STACK is only used as the stack of `run` below.
    let stack = unsafe { &mut (*core::ptr::addr_of_mut!(STACK)).0 };
    for b in stack.iter_mut() {
        // volatile so the painting is not elided
        // SAFETY: `b` is a valid, aligned, exclusive reference.
        unsafe { core::ptr::write_volatile(b, PAINT) };
    }
    let top = stack.as_mut_ptr() as usize + STACK_SIZE; // 64-byte aligned, so 16-byte aligned
                                                        // SAFETY: switches rsp to the top of a 1 MiB static region, calls `run` (a C-ABI function
                                                        // that preserves the callee-saved r12 holding the old rsp), then restores rsp. The call
                                                        // happens with rsp 16-byte aligned, as the System V ABI requires.
    unsafe {
        core::arch::asm!(
            "mov r12, rsp",
            "mov rsp, {top}",
            "call {entry}",
            "mov rsp, r12",
            top = in(reg) top,
            entry = sym run,
            out("r12") _,
            clobber_abi("C"),
        );
    }
    // SAFETY: `run` has returned; nothing uses STACK any more.
    let stack = unsafe { &(*core::ptr::addr_of!(STACK)).0 };
    let untouched = stack.iter().position(|&b| b != PAINT).unwrap_or(STACK_SIZE);
    let mut o = Out::new();
    let _ = writeln!(
        o,
        "stack high-water {} bytes (of {} painted)",
        STACK_SIZE - untouched,
        STACK_SIZE
    );
    o.flush();
    // SAFETY: single-threaded read.
    sys::exit(unsafe { EXIT_CODE })
}

#[panic_handler]
fn panic(info: &PanicInfo<'_>) -> ! {
    let mut o = Out::new();
    let _ = writeln!(o, "panic: {info}");
    o.flush();
    sys::exit(101)
}

// The C memory functions the compiler may call. Simple byte loops: the image's point is to
// need nothing from a C library, not speed (the runtime copies little).

/// # Safety
/// `dst` and `src` valid for `n` bytes, not overlapping.
#[no_mangle]
pub unsafe extern "C" fn memcpy(dst: *mut u8, src: *const u8, n: usize) -> *mut u8 {
    let mut i = 0;
    while i < n {
        // SAFETY: i < n and both pointers are valid for n bytes (the caller's contract).
        unsafe { *dst.add(i) = *src.add(i) };
        i += 1;
    }
    dst
}

/// # Safety
/// `dst` and `src` valid for `n` bytes; they may overlap.
#[no_mangle]
pub unsafe extern "C" fn memmove(dst: *mut u8, src: *const u8, n: usize) -> *mut u8 {
    if (dst as usize) <= (src as usize) {
        let mut i = 0;
        while i < n {
            // SAFETY: forward copy is correct when dst ≤ src; pointers valid for n bytes.
            unsafe { *dst.add(i) = *src.add(i) };
            i += 1;
        }
    } else {
        let mut i = n;
        while i > 0 {
            i -= 1;
            // SAFETY: backward copy is correct when dst > src; pointers valid for n bytes.
            unsafe { *dst.add(i) = *src.add(i) };
        }
    }
    dst
}

/// # Safety
/// `dst` valid for `n` bytes.
#[no_mangle]
pub unsafe extern "C" fn memset(dst: *mut u8, c: i32, n: usize) -> *mut u8 {
    let mut i = 0;
    while i < n {
        // SAFETY: i < n, dst valid for n bytes.
        unsafe { *dst.add(i) = c as u8 };
        i += 1;
    }
    dst
}

/// # Safety
/// `a` and `b` valid for `n` bytes.
#[no_mangle]
pub unsafe extern "C" fn memcmp(a: *const u8, b: *const u8, n: usize) -> i32 {
    let mut i = 0;
    while i < n {
        // SAFETY: i < n, both valid for n bytes.
        let (x, y) = unsafe { (*a.add(i), *b.add(i)) };
        if x != y {
            return x as i32 - y as i32;
        }
        i += 1;
    }
    0
}

/// # Safety
/// `a` and `b` valid for `n` bytes.
#[no_mangle]
pub unsafe extern "C" fn bcmp(a: *const u8, b: *const u8, n: usize) -> i32 {
    // SAFETY: same contract as memcmp.
    unsafe { memcmp(a, b, n) }
}

/// The precompiled `core` of the host target is built for unwinding and references this
/// symbol; with `panic = "abort"` nothing ever unwinds, so it is never called.
#[no_mangle]
pub extern "C" fn rust_eh_personality() {}
