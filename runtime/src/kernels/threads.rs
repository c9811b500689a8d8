//! The optional multi-threaded executor (`std` feature only; a `no_std` build has none): a
//! fixed pool of worker threads created once by [`set_threads`], and the split of one padded
//! convolution's output panels across it ([`super::dispatch::run_padded`] asks `active`).
//!
//! Each thread computes a contiguous range of 16-channel panels into its own disjoint part of
//! the output, with the same tiles and the same reduction order as one thread, so the results
//! are **bit-identical** for any thread count (tested). A call allocates nothing: the pool,
//! its threads and its synchronisation exist from `set_threads` on; a call publishes a pointer
//! to its task, wakes the workers (futex-based `Mutex` / `Condvar`), runs its own share on the
//! calling thread and waits until every worker is done. Calls from several threads at once
//! (tests run in parallel) take turns.
#![allow(unsafe_code)]

use std::boxed::Box;
use std::format;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex, OnceLock};

/// Most threads the pool takes (the calling thread included).
pub const MAX_THREADS: usize = 8;

/// A task: `f(i)` for thread index i in 0..threads.
type Task = dyn Fn(usize) + Sync;

/// The task pointer with its lifetime erased (see `Pool::run`'s safety argument).
#[derive(Clone, Copy)]
struct TaskPtr(*const Task);
// SAFETY: the pointee is `Sync`, and it is only dereferenced while `Pool::run` (which borrows
// it) is waiting for the workers, so sending the pointer to a worker is sound.
unsafe impl Send for TaskPtr {}

struct State {
    generation: u64,
    task: Option<TaskPtr>,
    pending: usize,
    started: usize,
}

/// A fixed pool: `threads − 1` workers plus the calling thread.
pub struct Pool {
    threads: usize,
    state: Mutex<State>,
    start: Condvar,
    done: Condvar,
    turn: Mutex<()>,
}

impl Pool {
    fn new(threads: usize) -> &'static Pool {
        let pool: &'static Pool = Box::leak(Box::new(Pool {
            threads,
            state: Mutex::new(State {
                generation: 0,
                task: None,
                pending: 0,
                started: 0,
            }),
            start: Condvar::new(),
            done: Condvar::new(),
            turn: Mutex::new(()),
        }));
        for i in 1..threads {
            std::thread::Builder::new()
                .name(format!("wrist-kernel-{i}"))
                .spawn(move || pool.work(i))
                .expect("spawning a kernel thread");
        }
        // ready when every worker runs (a thread's own start-up allocates; none is left for
        // the first call)
        let mut st = pool.state.lock().unwrap_or_else(|e| e.into_inner());
        while st.started < threads - 1 {
            st = pool.done.wait(st).unwrap_or_else(|e| e.into_inner());
        }
        drop(st);
        pool
    }

    /// Threads of the pool (the calling thread included).
    pub fn threads(&self) -> usize {
        self.threads
    }

    fn work(&self, index: usize) {
        let mut seen = 0u64;
        {
            let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
            st.started += 1;
            self.done.notify_all();
        }
        loop {
            let task = {
                let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
                while st.generation == seen {
                    st = self.start.wait(st).unwrap_or_else(|e| e.into_inner());
                }
                seen = st.generation;
                st.task
            };
            if let Some(t) = task {
                // SAFETY: `run` published this pointer for this generation and does not return
                // (so the task it borrows stays alive) until `pending` reaches 0 below.
                unsafe { (*t.0)(index) };
            }
            let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
            st.pending -= 1;
            if st.pending == 0 {
                self.done.notify_all();
            }
        }
    }

    /// Runs `f(i)` for every i in 0..threads: 0 on the calling thread, the others on the
    /// workers; returns when all have returned.
    pub fn run(&self, f: &(dyn Fn(usize) + Sync + '_)) {
        let _turn = self.turn.lock().unwrap_or_else(|e| e.into_inner());
        // SAFETY: only the lifetime is erased; the workers dereference the pointer only between
        // the publication below and `pending` reaching 0, and this function waits for that
        // before returning, so `f` outlives every use.
        let ptr = TaskPtr(unsafe {
            core::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), *const Task>(f)
        });
        {
            let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
            st.task = Some(ptr);
            st.pending = self.threads - 1;
            st.generation += 1;
        }
        self.start.notify_all();
        f(0);
        let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        while st.pending > 0 {
            st = self.done.wait(st).unwrap_or_else(|e| e.into_inner());
        }
        st.task = None;
    }
}

static POOL: OnceLock<&'static Pool> = OnceLock::new();
static ACTIVE: AtomicUsize = AtomicUsize::new(1);

/// Sets how many threads the convolutions use (1 = the calling thread only, the default). The
/// pool is created by the first call with n > 1, with n threads (at most [`MAX_THREADS`]), and
/// lives for the rest of the process; later calls choose any count up to its size. Returns
/// the count now in use.
pub fn set_threads(n: usize) -> usize {
    let n = n.clamp(1, MAX_THREADS);
    if n == 1 {
        ACTIVE.store(1, Ordering::Relaxed);
        return 1;
    }
    let pool = POOL.get_or_init(|| Pool::new(n));
    let n = n.min(pool.threads());
    ACTIVE.store(n, Ordering::Relaxed);
    n
}

/// Threads the convolutions use now.
pub fn threads() -> usize {
    ACTIVE.load(Ordering::Relaxed)
}

/// The pool and the thread count to use, when more than one.
pub(crate) fn active() -> Option<(&'static Pool, usize)> {
    let n = ACTIVE.load(Ordering::Relaxed);
    if n < 2 {
        return None;
    }
    POOL.get().map(|p| (*p, n))
}
