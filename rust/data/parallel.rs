//! Parallel map over chunk indices in which the calling thread works too.
//!
//! A pass over 1e6 samples lasts about a millisecond, about as long as it takes a sleeping
//! worker to be woken and get a core when another library's threads are busy on it (OpenBLAS
//! workers keep spinning for ~0.1 s after each call: every NumPy matrix product before ours
//! leaves one). With rayon's `par_iter` the calling thread only waits, so such a pass was
//! measured running on a single late worker while a core sat idle (scheduler trace, 8 ms
//! instead of 3). Here the caller claims chunks from a shared counter itself and helper jobs
//! (rayon workers) join whenever they get a core: the pass is never slower than running it on
//! the calling thread alone, and waits only for chunks a helper has already started.
//!
//! Every chunk's result lands in its own slot and is taken from there in index order (by
//! [`map_indexed`] into a vector, by [`fold_indexed`] into the caller's fold as soon as every
//! earlier result has been folded), so the output does not depend on which thread computed what.
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

/// Work shared between the caller and its helpers for one call of [`fold_indexed`].
struct Shared {
    next: AtomicUsize,
    /// `ready[i]`: chunk `i` has finished (its slot holds its result, or nothing if it
    /// panicked); set once, with Release, after the slot was written.
    ready: Box<[AtomicBool]>,
    n: usize,
    /// `run(i)` computes chunk `i` and stores its result. The pointee lives on the caller's
    /// stack: it is only dereferenced for a claimed index below `n`, and the caller does not
    /// return before all `n` of those have finished.
    run: *const (dyn Fn(usize) + Sync),
}

// SAFETY: `run` points to a `Sync` closure, called from several threads only as described above.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    /// Claims and runs one chunk; false when none is left.
    fn work_one(&self) -> bool {
        let i = self.next.fetch_add(1, Ordering::Relaxed);
        if i >= self.n {
            return false;
        }
        // SAFETY: i < n was claimed by this thread alone and has not finished, so the caller
        // is still waiting and the closure is alive.
        let run = unsafe { &*self.run };
        // A panic leaves the slot empty; the caller re-raises it once every chunk finished.
        let _ = catch_unwind(AssertUnwindSafe(|| run(i)));
        self.ready[i].store(true, Ordering::Release);
        true
    }

    /// Claims and runs chunks until none is left.
    fn work(&self) {
        while self.work_one() {}
    }
}

/// The slot array written through a raw pointer, one index per thread.
struct Slots<O>(*mut Option<O>);
// SAFETY: each slot is written by exactly one thread (the one that claimed its index) and taken
// by the caller only after that write finished (Release/Acquire on `ready`).
unsafe impl<O: Send> Send for Slots<O> {}
unsafe impl<O: Send> Sync for Slots<O> {}

#[cfg(test)]
/// `(0..n).map(f)` computed by the calling thread and up to `helpers` rayon workers.
pub fn map_indexed<O: Send, F: Fn(usize) -> O + Sync>(n: usize, helpers: usize, f: F) -> Vec<O> {
    let mut out = Vec::with_capacity(n);
    fold_indexed(n, helpers, f, |o| out.push(o));
    out
}

/// `fold(f(0)); fold(f(1)); …`, with the `f(i)` computed by the calling thread and up to
/// `helpers` rayon workers and folded, in index order, on the calling thread as they come in:
/// a result waits in its slot only until every earlier one has been folded (typically one or
/// two at a time, instead of all `n`).
pub fn fold_indexed<O: Send, F: Fn(usize) -> O + Sync, G: FnMut(O)>(
    n: usize,
    helpers: usize,
    f: F,
    mut fold: G,
) {
    if helpers == 0 || n < 2 {
        for i in 0..n {
            fold(f(i));
        }
        return;
    }
    let mut slots: Vec<Option<O>> = (0..n).map(|_| None).collect();
    let base = Slots(slots.as_mut_ptr());
    let run = |i: usize| {
        let out = f(i);
        let base = &base;
        // SAFETY: i < n, claimed once; see `Slots`.
        unsafe { *base.0.add(i) = Some(out) };
    };
    let run: &(dyn Fn(usize) + Sync) = &run;
    // SAFETY: only the lifetime is erased; see `Shared::run`.
    let run: *const (dyn Fn(usize) + Sync + 'static) = unsafe { std::mem::transmute(run) };
    let shared = Arc::new(Shared {
        next: AtomicUsize::new(0),
        ready: (0..n).map(|_| AtomicBool::new(false)).collect(),
        n,
        run,
    });
    for _ in 0..helpers.min(n - 1) {
        let shared = Arc::clone(&shared);
        rayon::spawn(move || shared.work());
    }
    // Results folded so far; a panic (in a chunk or in `fold`) is re-raised only once no helper
    // can touch this stack frame any more, i.e. after every chunk finished.
    let mut folded = 0;
    let mut panicked = false;
    let mut drain = |folded: &mut usize, panicked: &mut bool| {
        let mut progressed = false;
        while *folded < n && shared.ready[*folded].load(Ordering::Acquire) {
            // SAFETY: the slot's single write happened before `ready` was set (Acquire above);
            // nobody writes it again.
            let result = unsafe { (*base.0.add(*folded)).take() };
            match result {
                Some(o) if !*panicked => {
                    if catch_unwind(AssertUnwindSafe(|| fold(o))).is_err() {
                        *panicked = true;
                    }
                }
                Some(_) => {}
                None => *panicked = true,
            }
            *folded += 1;
            progressed = true;
        }
        progressed
    };
    while shared.work_one() {
        drain(&mut folded, &mut panicked);
    }
    // Only chunks already started by a helper remain: wait for them (briefly spinning, as they
    // are short, then leaving the core to whoever holds one).
    let mut spins = 0u32;
    while folded < n {
        if drain(&mut folded, &mut panicked) {
            continue;
        }
        if spins < 1 << 12 {
            std::hint::spin_loop();
            spins += 1;
        } else {
            std::thread::yield_now();
        }
    }
    drop(slots);
    if panicked {
        resume_unwind(Box::new("a chunk kernel panicked"));
    }
}

/// Helper jobs for a parallel pass: one fewer than rayon's threads, the caller being the other.
pub fn helpers() -> usize {
    rayon::current_num_threads().saturating_sub(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_in_index_order_whatever_the_helpers() {
        for helpers in [0, 1, 3, 8] {
            let out = map_indexed(1000, helpers, |i| i * i);
            assert_eq!(out, (0..1000).map(|i| i * i).collect::<Vec<_>>());
        }
        assert!(map_indexed(0, 2, |i| i).is_empty());
        assert_eq!(map_indexed(1, 2, |i| i + 7), vec![7]);
    }

    #[test]
    fn every_index_runs_exactly_once() {
        let counts: Vec<AtomicUsize> = (0..500).map(|_| AtomicUsize::new(0)).collect();
        map_indexed(500, 4, |i| counts[i].fetch_add(1, Ordering::Relaxed));
        assert!(counts.iter().all(|c| c.load(Ordering::Relaxed) == 1));
    }

    #[test]
    fn a_panicking_chunk_panics_the_caller_after_all_chunks_finished() {
        let finished = AtomicUsize::new(0);
        let result = catch_unwind(AssertUnwindSafe(|| {
            map_indexed(64, 2, |i| {
                if i == 13 {
                    panic!("chunk 13");
                }
                finished.fetch_add(1, Ordering::Relaxed);
            })
        }));
        assert!(result.is_err());
        assert_eq!(finished.load(Ordering::Relaxed), 63);
    }

    #[test]
    fn fold_sees_results_in_index_order_as_they_come_in() {
        for helpers in [0, 1, 3] {
            let mut seen = Vec::new();
            fold_indexed(
                400,
                helpers,
                |i| {
                    if i % 97 == 0 {
                        std::thread::sleep(std::time::Duration::from_millis(2));
                        // a straggler
                    }
                    i * 3
                },
                |v| seen.push(v),
            );
            assert_eq!(seen, (0..400).map(|i| i * 3).collect::<Vec<_>>());
        }
    }

    #[test]
    fn a_panicking_fold_panics_the_caller_after_all_chunks_finished() {
        let computed = AtomicUsize::new(0);
        let mut folded = 0;
        let result = catch_unwind(AssertUnwindSafe(|| {
            fold_indexed(
                64,
                2,
                |i| {
                    computed.fetch_add(1, Ordering::Relaxed);
                    i
                },
                |i| {
                    if i == 5 {
                        panic!("fold 5");
                    }
                    folded += 1;
                },
            )
        }));
        assert!(result.is_err());
        assert_eq!(computed.load(Ordering::Relaxed), 64);
        assert_eq!(folded, 5); // nothing is folded after the panic
    }

    #[test]
    fn works_inside_a_dedicated_pool() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        let out = pool.install(|| map_indexed(300, helpers(), |i| i as f64 * 0.5));
        assert_eq!(out.len(), 300);
        assert_eq!(out[299], 149.5);
        assert_eq!(pool.install(helpers), 2);
    }
}
