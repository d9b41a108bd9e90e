//! One helper thread for the fixed-memory runtime: [`Helper::join`] runs one closure on the
//! calling thread and another on the helper, and returns when both are done. Spawned once, at
//! init; a join allocates nothing (a pointer to the closure on the caller's stack is handed
//! over through an atomic, the helper woken with `unpark`), which `std::thread::scope` (a new
//! thread per call) and rayon (its queues allocate as they grow) do not give.
//!
//! The helper spins for a while after each job (~32,000 pause instructions, about a
//! millisecond), then parks: within a decision the next job follows in microseconds, and after
//! the decision's last job it holds its core for that millisecond, then sleeps until the next.
//! `join` takes `&mut self`, so one caller at a time posts, and neither half can post again.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU8, Ordering};
use std::sync::Arc;
use std::thread::{self, JoinHandle};

use super::WorkspaceError;

const IDLE: u8 = 0;
const POSTED: u8 = 1;
const DONE: u8 = 2;
const EXIT: u8 = 3;
/// Spins before the helper parks (about 1 ms: the latency bench's figures were measured so).
const HELPER_SPINS: u32 = 1 << 15;
/// Spins before the waiting caller starts yielding its core.
const CALLER_SPINS: u32 = 1 << 12;

/// The job as the helper calls it.
type Job<'a> = &'a mut (dyn FnMut() + Send + 'a);

#[derive(Debug)]
struct Shared {
    state: AtomicU8,
    /// A `*mut Job` on the posting caller's stack, valid until the helper sets `DONE`.
    job: AtomicPtr<()>,
    /// The last job panicked.
    panicked: AtomicBool,
}

/// The helper thread (see the module docs). Dropping it stops and joins the thread.
#[derive(Debug)]
pub struct Helper {
    shared: Arc<Shared>,
    worker: Option<JoinHandle<()>>,
}

/// A result the helper could not give because its job panicked.
const PANICKED: WorkspaceError = WorkspaceError {
    op: "helper thread (its job panicked)",
    need: 0,
    have: 0,
};

impl Helper {
    /// Starts the thread; it runs `on_start` first (to pin it to a core or set its priority).
    pub fn spawn(on_start: fn()) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            state: AtomicU8::new(IDLE),
            job: AtomicPtr::new(std::ptr::null_mut()),
            panicked: AtomicBool::new(false),
        });
        let s = Arc::clone(&shared);
        let worker = thread::Builder::new()
            .name("fixed-memory-helper".into())
            .spawn(move || {
                // A hook that panics leaves a finished thread, which `join` reports as such.
                if catch_unwind(on_start).is_ok() {
                    work(&s);
                }
            })?;
        Ok(Helper {
            shared,
            worker: Some(worker),
        })
    }

    /// `a` here and `b` on the helper, side by side; both results once both are done (also
    /// when `a` panics: the caller does not unwind past `b`'s borrows before `b` ends). A helper
    /// thread that is gone gives `b`'s result as an error.
    pub fn join<A, B>(
        &mut self,
        a: A,
        b: B,
    ) -> (Result<(), WorkspaceError>, Result<(), WorkspaceError>)
    where
        A: FnOnce() -> Result<(), WorkspaceError>,
        B: FnOnce() -> Result<(), WorkspaceError> + Send,
    {
        let mut b = Some(b);
        let mut out = None;
        let ra;
        {
            let mut call = || {
                if let Some(b) = b.take() {
                    out = Some(b());
                }
            };
            let mut job: Job<'_> = &mut call;
            let Some(worker) = &self.worker else {
                return (a(), Err(PANICKED));
            };
            self.shared.panicked.store(false, Ordering::Relaxed);
            let wait = WaitForHelper(&self.shared, worker);
            let ptr: *mut Job<'_> = &mut job;
            self.shared.job.store(ptr.cast(), Ordering::Relaxed);
            self.shared.state.store(POSTED, Ordering::Release);
            worker.thread().unpark();
            ra = a();
            drop(wait);
        }
        let panicked = self.shared.panicked.swap(false, Ordering::Relaxed);
        let rb = match (out, panicked) {
            (Some(r), false) => r,
            _ => Err(PANICKED),
        };
        (ra, rb)
    }
}

/// Waits, on drop, until the helper has finished the posted job (or its thread is gone: then
/// the job never runs, and is reported as panicked), then marks it idle.
struct WaitForHelper<'a>(&'a Shared, &'a JoinHandle<()>);

impl Drop for WaitForHelper<'_> {
    fn drop(&mut self) {
        let mut spins = 0u32;
        while self.0.state.load(Ordering::Acquire) != DONE {
            if self.1.is_finished() {
                // Nothing will read the job now: the frame may go.
                self.0.panicked.store(true, Ordering::Relaxed);
                break;
            }
            if spins < CALLER_SPINS {
                spins += 1;
                std::hint::spin_loop();
            } else {
                thread::yield_now();
            }
        }
        self.0.state.store(IDLE, Ordering::Relaxed);
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        self.shared.state.store(EXIT, Ordering::Release);
        if let Some(w) = self.worker.take() {
            w.thread().unpark();
            // A helper that panicked outside a job has nothing left to report.
            let _ = w.join();
        }
    }
}

fn work(s: &Shared) {
    loop {
        let mut spins = 0u32;
        loop {
            match s.state.load(Ordering::Acquire) {
                POSTED => break,
                EXIT => return,
                _ if spins < HELPER_SPINS => {
                    spins += 1;
                    std::hint::spin_loop();
                }
                // Woken by the next post or by the drop (a spurious wake re-checks).
                _ => thread::park(),
            }
        }
        let job = s.job.load(Ordering::Relaxed).cast::<Job<'static>>();
        // SAFETY: `join` stored a pointer to a `Job` on its stack before publishing POSTED
        // (Release, read above with Acquire) and does not leave that frame, by return or by
        // unwind, until it reads DONE below; nothing else touches the job meanwhile.
        let ran = catch_unwind(AssertUnwindSafe(|| unsafe { (*job)() }));
        if let Err(payload) = ran {
            s.panicked.store(true, Ordering::Relaxed);
            // Dropped here, before DONE: a payload whose drop panics ends this thread, which
            // the waiting caller then sees finished.
            drop(payload);
        }
        s.state.store(DONE, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MOD-033: both halves run and both results come back, many times over; a panicking job
    /// is reported as an error, and the helper keeps serving.
    #[test]
    fn mod_033_join_runs_both_halves_and_survives_a_panicking_job() {
        let mut helper = Helper::spawn(|| {}).expect("a thread");
        let (mut left, mut right) = (vec![0u32; 64], vec![0u32; 64]);
        for round in 1..=500u32 {
            let (a, b) = helper.join(
                || {
                    left.iter_mut().for_each(|v| *v += round);
                    Ok(())
                },
                || {
                    right.iter_mut().for_each(|v| *v += 2 * round);
                    Ok(())
                },
            );
            assert_eq!((a, b), (Ok(()), Ok(())));
        }
        let total: u32 = (1..=500).sum();
        assert!(left.iter().all(|&v| v == total) && right.iter().all(|&v| v == 2 * total));
        let (a, b) = helper.join(|| Ok(()), || panic!("a job that panics"));
        assert_eq!(a, Ok(()));
        assert_eq!(b, Err(PANICKED));
        let (_, b) = helper.join(|| Ok(()), || Err(WorkspaceError::new("after", 1, 0)));
        assert_eq!(b, Err(WorkspaceError::new("after", 1, 0)));
        assert_eq!(
            helper.join(|| Ok(()), || Ok(())),
            (Ok(()), Ok(())),
            "no stale panic"
        );
    }

    /// MOD-033: a helper whose start hook panicked is a finished thread: a join runs `a`,
    /// reports `b` as an error and does not hang.
    #[test]
    fn mod_033_a_helper_that_never_started_is_an_error_not_a_hang() {
        let mut helper = Helper::spawn(|| panic!("a hook that panics")).expect("a thread");
        let (mut ran_a, mut ran_b) = (false, false);
        let (a, b) = helper.join(
            || {
                ran_a = true;
                Ok(())
            },
            || {
                ran_b = true;
                Ok(())
            },
        );
        assert_eq!((a, b), (Ok(()), Err(PANICKED)));
        assert!(ran_a && !ran_b);
    }
}
