//! Timing harness of the stream separator, pyo3-free: `cargo bench --bench stream`.
//!
//! Pushes a stationary 3-channel mixture in chunks of 4096 samples at the defaults (an update at
//! every block end) and with `update_every = 2^19` (no update inside the timed pushes), and one
//! read pass `W x` of the same chunk, interleaved; prints medians of repeated sweeps in CPU µs per
//! chunk, the update's cost (the difference) and the allocations per chunk (a counting
//! allocator). `cargo bench --bench stream -- N LOOPS` sets
//! the channel count and the number of sweeps (for a profiler, e.g. `perf record`).
mod common;
use _core::{Chunk, Elem, Out, StreamOptions, StreamSeparator};
use faer::{MatMut, MatRef};
use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicU64, Ordering};

/// The system allocator, counting allocations (to show that pushes allocate nothing).
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The calling thread's CPU time in seconds (less disturbed by a loaded machine than the wall
/// clock).
fn cpu_now() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec to write into.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// Independent non-Gaussian sources (uniform, Laplacian-like, binary) mixed into `n` channels.
fn mixture(n: usize, len: usize) -> Vec<f64> {
    let s = common::sources(n, len);
    let mut x = vec![0.0; n * len];
    for i in 0..n {
        for j in 0..n {
            let a = if i == j {
                1.0
            } else {
                0.3 + 0.1 * ((i * 7 + j * 3) % 5) as f64
            };
            for t in 0..len {
                x[i * len + t] += a * s[j * len + t];
            }
        }
        for t in 0..len {
            x[i * len + t] += 1.0 + i as f64;
        }
    }
    x
}

const CHUNK_LEN: usize = 4096;
const TOTAL: usize = 1 << 19;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// µs per chunk of pushing `x` (after `warm` samples) through a separator with `update_every`.
/// Also the allocations per chunk.
fn pushes(x: &[f64], n: usize, len: usize, update_every: usize, loops: usize) -> (Vec<f64>, f64) {
    let mut opts = StreamOptions::new(n);
    opts.update_every = update_every;
    let mut sep = StreamSeparator::new(opts, Elem::F64).unwrap();
    let all = MatRef::from_row_major_slice(x, n, len);
    let warm = 3 * 4096;
    let mut out = vec![0.0; n * warm];
    sep.push(
        &Chunk::f64(all.subcols(0, warm)),
        &mut Out::f64(MatMut::from_row_major_slice_mut(&mut out, n, warm)),
    )
    .unwrap();
    let mut out = vec![0.0; n * CHUNK_LEN];
    let chunks = (len - warm) / CHUNK_LEN;
    let mut times = Vec::with_capacity(loops);
    let mut allocations = 0;
    for _ in 0..loops {
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let start = cpu_now();
        for c in 0..chunks {
            let chunk = Chunk::f64(all.subcols(warm + c * CHUNK_LEN, CHUNK_LEN));
            let mut o = Out::f64(MatMut::from_row_major_slice_mut(&mut out, n, CHUNK_LEN));
            sep.push(black_box(&chunk), &mut o).unwrap();
        }
        times.push((cpu_now() - start) * 1e6 / chunks as f64);
        allocations += ALLOCATIONS.load(Ordering::Relaxed) - before;
    }
    (times, allocations as f64 / (loops * chunks) as f64)
}

/// µs per chunk of one read pass `y = W x` (plain loops, contiguous rows).
fn read_passes(x: &[f64], n: usize, len: usize, loops: usize) -> Vec<f64> {
    let w: Vec<f64> = (0..n * n).map(|j| 0.1 + 0.01 * j as f64).collect();
    let mut out = vec![0.0; n * CHUNK_LEN];
    let chunks = len / CHUNK_LEN;
    let mut times = Vec::new();
    for _ in 0..loops {
        let start = cpu_now();
        for c in 0..chunks {
            let t0 = c * CHUNK_LEN;
            for r in 0..n {
                let dst = &mut out[r * CHUNK_LEN..(r + 1) * CHUNK_LEN];
                let wr = &w[r * n..(r + 1) * n];
                let row0 = &x[t0..t0 + CHUNK_LEN];
                for (d, &v) in dst.iter_mut().zip(row0) {
                    *d = wr[0] * v;
                }
                for i in 1..n {
                    let row = &x[i * len + t0..i * len + t0 + CHUNK_LEN];
                    for (d, &v) in dst.iter_mut().zip(row) {
                        *d += wr[i] * v;
                    }
                }
            }
            black_box(&mut out);
        }
        times.push((cpu_now() - start) * 1e6 / chunks as f64);
    }
    times
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let n = args.first().copied().unwrap_or(3);
    let loops = args.get(1).copied().unwrap_or(15);
    let len = TOTAL + 3 * 4096;
    let x = mixture(n, len);
    let mut with_updates = Vec::new();
    let mut without = Vec::new();
    let mut read = Vec::new();
    let (mut alloc_updates, mut alloc_without) = (0.0, 0.0);
    for _ in 0..loops {
        let (t, a) = pushes(&x, n, len, 4096, 1);
        with_updates.extend(t);
        alloc_updates = a;
        let (t, a) = pushes(&x, n, len, 1 << 19, 1);
        without.extend(t);
        alloc_without = a;
        read.extend(read_passes(&x, n, len, 1));
    }
    let (p, q, r) = (median(with_updates), median(without), median(read));
    println!(
        "n = {n}, chunk {CHUNK_LEN}: push {p:.2} µs ({:.2} read passes, {:.1} M samples/s); \
         without updates {q:.2} µs ({:.2} passes); read pass {r:.2} µs; update ≈ {:.2} µs; \
         allocations per chunk {alloc_updates:.1} (without updates {alloc_without:.1})",
        p / r,
        CHUNK_LEN as f64 / p,
        q / r,
        p - q
    );
}
