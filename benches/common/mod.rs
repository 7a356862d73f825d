//! Test data shared by the Rust benchmarks (a module, not a bench target of its own).

/// Independent non-Gaussian sources (n × len, row-major): uniform, Laplacian-like and binary
/// rows in turn, from a fixed xorshift seed so every run times the same data.
pub fn sources(n: usize, len: usize) -> Vec<f64> {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut uniform = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut s = vec![0.0; n * len];
    for (idx, v) in s.iter_mut().enumerate() {
        let u = uniform();
        *v = match (idx / len) % 3 {
            0 => u - 0.5,
            1 => (u.max(1e-300)).ln() * if uniform() < 0.5 { -1.0 } else { 1.0 },
            _ => {
                if u < 0.5 {
                    -1.0
                } else {
                    1.0
                }
            }
        };
    }
    s
}
