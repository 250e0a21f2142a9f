//! `join(a, b)`: `a` on the calling thread, `b` on one helper thread if it
//! takes it in time, else on the caller after `a` (a helper that is busy
//! or asleep never delays the caller past doing both itself). One helper
//! per process, always the same thread, so `b`'s half of a factor stays in
//! its core's cache from one solve to the next: with `rayon::join`, whose
//! halves land on either pool thread, a split solve of an L = 64 factor
//! was no faster than one thread's (`sparse::tests::split_table`).
//!
//! The helper is offered work only while fewer solves run than there are
//! cores ([`Running`]): with a worker per core busy, it would only take a
//! core from another job.

use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU8, AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::thread::Thread;
use std::time::{Duration, Instant};

/// A `b` handed over: its closure, and its state.
struct Task {
    run: *mut (dyn FnMut() + Send),
    /// `WAITING` until the helper takes it (`TAKEN`), then `DONE` or
    /// `PANICKED`.
    state: AtomicU8,
    panic: std::cell::Cell<Option<Box<dyn std::any::Any + Send>>>,
}

const WAITING: u8 = 0;
const TAKEN: u8 = 1;
const DONE: u8 = 2;
const PANICKED: u8 = 3;

struct Helper {
    slot: AtomicPtr<Task>,
    asleep: AtomicBool,
    thread: Thread,
}

/// How long the helper spins for a next task before it sleeps. A
/// sleeping helper still serves (the caller's own half gives it time to
/// wake), but late; a spinning one seemed to take time from the caller on
/// a contended host. The 10 L = 64 standard scenes (Newton, 7 interleaved
/// runs of `fibernet bench --one` with and without the helper, the sums
/// of each scene's median): at 1 ms 4063 against 3966 ms on one thread
/// (slower), at 50 us 3825 against 3980 (9 of 10 faster:
/// p = 0.8 at 1e-6 244 against 275 ms, at 1e-2 127 against 142).
const SPIN: Duration = Duration::from_micros(50);

/// Solves in progress in this process.
static RUNNING: AtomicUsize = AtomicUsize::new(0);

/// False: every `join` runs both halves here (`fibernet bench`'s
/// one-thread Newton row, which prices the helper).
static ENABLED: AtomicBool = AtomicBool::new(true);

/// Lets `join` use the helper thread (the default) or not.
pub fn set_enabled(on: bool) {
    ENABLED.store(on, Ordering::Relaxed);
}

/// Whether work may use a second thread ([`set_enabled`]).
pub fn enabled() -> bool {
    ENABLED.load(Ordering::Relaxed)
}

/// Threads of work running in this process: a service job, a study's
/// thread while it takes points.
static BUSY: AtomicUsize = AtomicUsize::new(0);

/// Threads of work running now ([`Busy`]). A study takes another thread
/// only while this is below its thread count: unlike the count of solves
/// running, it does not drop between one job's solves.
pub fn busy() -> usize {
    BUSY.load(Ordering::SeqCst)
}

/// One unit of a counter ([`Busy`], [`Running`]) while it lives.
pub struct Counted(&'static AtomicUsize);

impl Counted {
    fn enter(counter: &'static AtomicUsize) -> Counted {
        counter.fetch_add(1, Ordering::SeqCst);
        Counted(counter)
    }
}

impl Drop for Counted {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Counts a thread of work as running while its guard lives.
pub struct Busy;

impl Busy {
    pub fn enter() -> Counted {
        Counted::enter(&BUSY)
    }
}

/// Counts a solve as running while its guard lives.
pub struct Running;

impl Running {
    pub fn enter() -> Counted {
        Counted::enter(&RUNNING)
    }
}

#[cfg(test)]
thread_local! {
    /// Offer to the helper even while the cores are busy (tests run
    /// beside solves).
    pub static FORCE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn forced() -> bool {
    #[cfg(test)]
    return FORCE.with(|f| f.get());
    #[cfg(not(test))]
    false
}

pub fn cores() -> usize {
    static CORES: OnceLock<usize> = OnceLock::new();
    *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// Memory the machine can give without swapping (`MemAvailable` of
/// `/proc/meminfo`), in bytes; None where that is not known.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn helper() -> Option<&'static Helper> {
    static HELPER: OnceLock<Option<&'static Helper>> = OnceLock::new();
    *HELPER.get_or_init(|| {
        if cores() < 2 {
            return None;
        }
        let (tx, rx) = std::sync::mpsc::channel::<&'static Helper>();
        std::thread::Builder::new()
            .name("fibernet-pair".into())
            .spawn(move || {
                let h: &'static Helper = Box::leak(Box::new(Helper {
                    slot: AtomicPtr::new(std::ptr::null_mut()),
                    asleep: AtomicBool::new(false),
                    thread: std::thread::current(),
                }));
                let _ = tx.send(h);
                serve(h);
            })
            .ok()?;
        rx.recv().ok()
    })
}

fn serve(h: &'static Helper) -> ! {
    let mut idle = Instant::now();
    loop {
        let p = h.slot.swap(std::ptr::null_mut(), Ordering::Acquire);
        if p.is_null() {
            if idle.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                h.asleep.store(true, Ordering::SeqCst);
                if h.slot.load(Ordering::SeqCst).is_null() {
                    std::thread::park();
                }
                h.asleep.store(false, Ordering::SeqCst);
                idle = Instant::now();
            }
            continue;
        }
        // SAFETY: the caller keeps the task alive until its state is DONE
        // or PANICKED, and only the helper took it (swap).
        let task = unsafe { &*p };
        task.state.store(TAKEN, Ordering::Release);
        let r = catch_unwind(AssertUnwindSafe(|| unsafe { (*task.run)() }));
        match r {
            Ok(()) => task.state.store(DONE, Ordering::Release),
            Err(e) => {
                task.panic.set(Some(e));
                task.state.store(PANICKED, Ordering::Release);
            }
        }
        idle = Instant::now();
    }
}

/// Runs `a` and `b`, `b` perhaps on the helper thread; returns when both
/// are done, and whether the helper ran `b`. Callers must not depend on
/// which thread ran it.
pub fn join(a: impl FnOnce(), b: impl FnOnce() + Send) -> bool {
    let spare =
        ENABLED.load(Ordering::Relaxed) && (RUNNING.load(Ordering::Relaxed) < cores() || forced());
    let Some(h) = helper().filter(|_| spare) else {
        a();
        b();
        return false;
    };
    let mut b = Some(b);
    let mut run_b = || {
        if let Some(b) = b.take() {
            b()
        }
    };
    let run: &mut (dyn FnMut() + Send) = &mut run_b;
    // SAFETY (lifetime erased): this frame outlives the task's use, below.
    let run: *mut (dyn FnMut() + Send + 'static) = unsafe { std::mem::transmute(run) };
    let task = Task {
        run,
        state: AtomicU8::new(WAITING),
        panic: std::cell::Cell::new(None),
    };
    let tp = &task as *const Task as *mut Task;
    // SeqCst with the helper's `asleep` then `slot`: it sees the task or
    // this sees it asleep.
    let offered = h
        .slot
        .compare_exchange(
            std::ptr::null_mut(),
            tp,
            Ordering::SeqCst,
            Ordering::Relaxed,
        )
        .is_ok();
    if offered && h.asleep.load(Ordering::SeqCst) {
        h.thread.unpark();
    }
    let ra = catch_unwind(AssertUnwindSafe(a));
    // Not taken yet: take it back and run it here.
    let mine = !offered
        || h.slot
            .compare_exchange(
                tp,
                std::ptr::null_mut(),
                Ordering::Acquire,
                Ordering::Relaxed,
            )
            .is_ok();
    if mine {
        // SAFETY: no other thread has the task.
        unsafe { (*run)() };
    } else {
        loop {
            match task.state.load(Ordering::Acquire) {
                DONE => break,
                PANICKED => {
                    if let Some(e) = task.panic.take() {
                        resume_unwind(e);
                    }
                    break;
                }
                _ => std::hint::spin_loop(),
            }
        }
    }
    if let Err(e) = ra {
        resume_unwind(e);
    }
    !mine
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On Linux the memory available is read, and lies below the total.
    #[cfg(target_os = "linux")]
    #[test]
    fn available_memory_is_read_below_the_total() {
        let total: u64 = std::fs::read_to_string("/proc/meminfo")
            .unwrap()
            .lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .and_then(|v| v.split_whitespace().next()?.parse().ok())
            .unwrap();
        let avail = available_memory().expect("MemAvailable read");
        assert!(
            avail > 1 << 20 && avail <= total * 1024,
            "{avail} of {total} kB"
        );
    }

    /// Both halves run, each once, with their effects visible after; a
    /// panic in either reaches the caller, after the other half is done,
    /// and the helper serves on.
    #[test]
    fn join_runs_both_halves_and_passes_on_panics() {
        FORCE.with(|f| f.set(true));
        let mut helped = 0;
        for k in 0..50u64 {
            // `a` waits a little for `b`, as a solve's own half gives the
            // helper time to take its half.
            let (mut x, mut y) = (0u64, 0u64);
            let b_done = AtomicBool::new(false);
            let a = || {
                let t = Instant::now();
                while !b_done.load(Ordering::Acquire) && t.elapsed() < Duration::from_millis(5) {
                    std::hint::spin_loop();
                }
                x = k * 2;
            };
            let b = || {
                y = k * 3;
                b_done.store(true, Ordering::Release);
            };
            helped += usize::from(join(a, b));
            assert_eq!((x, y), (2 * k, 3 * k));
        }
        if cores() >= 2 {
            assert!(helped > 0, "the helper never ran a half");
        }
        for b_panics in [false, true] {
            let mut other = false;
            let r = catch_unwind(AssertUnwindSafe(|| {
                join(
                    || {
                        if !b_panics {
                            panic!("a");
                        }
                        other = true;
                    },
                    || {
                        if b_panics {
                            panic!("b");
                        }
                    },
                )
            }));
            assert!(r.is_err());
            assert_eq!(other, b_panics);
        }
        let (mut x, mut y) = (0, 0);
        join(|| x = 1, || y = 2);
        assert_eq!((x, y), (1, 2));
        FORCE.with(|f| f.set(false));
    }
}
